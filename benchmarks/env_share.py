"""The share of a training run's wall time spent in the environment, per PDE.

Trains each PDE's ``default`` preset for a few rounds (``--episodes``, the preset's batch of
envs and updates) under ``cProfile`` and splits the wall time into the env (resets and steps of
:class:`sparsepolicy.envs.BatchedControl`: the solver, observations, rewards) and the rest (the
learner's updates, acting, the replay buffer, evaluation, logging). The profile's overhead
falls on both alike; read the shares, not the seconds.

    python benchmarks/env_share.py [--pdes ks,ks2d,kolmogorov] [--agent l0-local-td3]
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import tempfile
import time
from pathlib import Path

from sparsepolicy._threads import set_threads
from sparsepolicy.envs.core import BatchedControl
from sparsepolicy.experiments.config import preset
from sparsepolicy.experiments.train import train


def env_seconds(stats: pstats.Stats) -> float:
    """Cumulative seconds in ``BatchedControl.reset`` and ``.step`` (they never nest)."""
    total = 0.0
    for (filename, _, name), (_, _, _, cumulative, _) in stats.stats.items():
        if filename.endswith("envs/core.py") and name in ("reset", "step"):
            total += cumulative
    return total


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pdes", default="ks,ks2d,kolmogorov")
    parser.add_argument("--agent", default="l0-local-td3")
    parser.add_argument("--episodes", type=int, default=32, help="episodes per PDE")
    args = parser.parse_args()
    set_threads(1)
    assert BatchedControl.step.__module__ == "sparsepolicy.envs.core"
    print(f"{args.agent}, 'default' preset, {args.episodes} episodes each, 1 thread\n")
    print(f"{'pde':<12}{'episodes':>9}{'steps':>7}{'wall s':>9}{'env s':>8}{'env share':>11}")
    for env in args.pdes.split(","):
        config = preset(
            "default", env, agent=args.agent, episodes=args.episodes, eval_every=0, seed=1
        )
        profile = cProfile.Profile()
        with tempfile.TemporaryDirectory() as tmp:
            start = time.perf_counter()
            profile.runcall(train, config, Path(tmp) / "run")
            wall = time.perf_counter() - start
        inside = env_seconds(pstats.Stats(profile))
        steps = config.max_episode_steps or config.pde_entry.pde.timeline.n_control_steps
        print(
            f"{env:<12}{args.episodes:>9}{steps:>7}{wall:>9.1f}{inside:>8.1f}{inside / wall:>10.0%}"
        )


if __name__ == "__main__":
    main()
