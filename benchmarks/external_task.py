"""Is the external-task path the bottleneck? KS as a black box against the native path, and a
slow simulator stepped in worker processes.

Two tables, each measured in one run, ``--repeats`` times, medians:

1. **KS, native against black box** (``examples/black_boxes.py``: the product's own KS reached
   only through gymnasium ``make``). First the vector step of 8 sub-envs: the native batched
   solver (one call for all 8), the same single env stepped 8 times in a loop (what any
   black box costs: the strongest fair baseline of the wrapper), and the task's vector env
   around it. Then the wall seconds and episodes per second of a TD3 training run
   (``l0-poly-td3``, the smoke preset at ``--episodes`` episodes of ``--steps`` control steps
   and ``--updates`` gradient steps per episode) on each, alternated, and their ratio (target:
   the black box at least 0.8x the native rate). The two runs' metrics are compared too: the
   same seed gives the same training on both (KS's initial condition draws nothing from the
   generator).
2. **A simulator that waits** (``examples/slow_task.py``: 20 ms per step, no core busy):
   control steps per second of 8 sub-envs over one 50-step episode, in this process and in 1,
   2 and 4 worker processes (target: 4 workers at least 3x 1 worker).

::

    python benchmarks/external_task.py [--repeats 3] [--episodes 16] [--steps 250] [--updates 100]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
sys.path.append(str(EXAMPLES))

from black_boxes import ks_black_box  # noqa: E402
from slow_task import slow  # noqa: E402

import sparsepolicy  # noqa: E402
from sparsepolicy._threads import set_threads  # noqa: E402
from sparsepolicy.envs import ParametricPDEEnv, make_vec  # noqa: E402
from sparsepolicy.experiments.config import preset  # noqa: E402
from sparsepolicy.experiments.rollout import run_episodes  # noqa: E402
from sparsepolicy.experiments.train import train  # noqa: E402


def training_seconds(
    env: str, episodes: int, steps: int, updates: int, out: Path
) -> tuple[float, str]:
    """Wall seconds of one training run on ``env`` and its last metrics row."""
    config = preset(
        "smoke",
        env,
        agent="l0-poly-td3",
        episodes=episodes,
        max_episode_steps=steps,
        updates_per_episode=updates,
    )
    start = time.perf_counter()
    train(config, out / env)
    seconds = time.perf_counter() - start
    return seconds, (out / env / "metrics.csv").read_text().splitlines()[-1]


def step_milliseconds(step, steps: int = 200) -> float:
    """Milliseconds per call of ``step()`` (after a warm-up call)."""
    step()
    start = time.perf_counter()
    for _ in range(steps):
        step()
    return (time.perf_counter() - start) / steps * 1e3


def ks_step_costs(black_box_id: str, n: int = 8) -> dict[str, float]:
    """Milliseconds per vector step of ``n`` KS sub-envs on each path."""
    action = np.zeros((n, 8), np.float32)
    native = make_vec("sparsepolicy/KuramotoSivashinsky-v0", n, autoreset_mode="Disabled")
    task = make_vec(black_box_id, n, autoreset_mode="Disabled")
    singles = [ParametricPDEEnv("ks") for _ in range(n)]
    for env in (native, task):
        env.reset(seed=0)
    for i, env in enumerate(singles):
        env.reset(seed=i)

    def loop() -> None:
        for i, env in enumerate(singles):
            env.step(action[i])

    return {
        "native, batched (one solver call)": step_milliseconds(lambda: native.step(action)),
        "the single env, 8 calls in a loop": step_milliseconds(loop),
        "black box (TaskVectorEnv around it)": step_milliseconds(lambda: task.step(action)),
    }


def worker_rate(env_id: str, workers: int | None, n: int = 8) -> float:
    """Control steps per second of ``n`` sub-envs over one episode (workers already started)."""
    env = make_vec(env_id, n, autoreset_mode="Disabled", workers=workers)
    zero = np.zeros((n, env.pde.n_actuators), np.float32)
    start = time.perf_counter()
    episodes = run_episodes(env, lambda obs: zero, seed=0)
    seconds = time.perf_counter() - start
    env.close()
    return float(episodes.steps.sum()) / seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--episodes", type=int, default=16)
    parser.add_argument("--steps", type=int, default=250)
    parser.add_argument("--updates", type=int, default=100)
    args = parser.parse_args()
    set_threads(1)
    black_box = sparsepolicy.register_pde("ks-black-box", ks_black_box)
    costs: dict[str, list[float]] = {}
    for _ in range(args.repeats):
        for label, ms in ks_step_costs(black_box.env_id).items():
            costs.setdefault(label, []).append(ms)
    loop = statistics.median(costs["the single env, 8 calls in a loop"])
    print(f"## KS, one vector step of 8 sub-envs, medians of {args.repeats}")
    print()
    print("| path | ms / step | ratio of the loop's rate |")
    print("|---|---:|---:|")
    for label, values in costs.items():
        ms = statistics.median(values)
        print(f"| {label} | {ms:.3f} | {loop / ms:.2f}x |")
    print()
    slow_entry = sparsepolicy.register_pde("slow", slow)

    times: dict[str, list[float]] = {"ks": [], "ks-black-box": []}
    metrics: dict[str, set[str]] = {"ks": set(), "ks-black-box": set()}
    for _ in range(args.repeats):
        for env in times:
            with tempfile.TemporaryDirectory() as tmp:
                seconds, last = training_seconds(
                    env, args.episodes, args.steps, args.updates, Path(tmp)
                )
            times[env].append(seconds)
            metrics[env].add(last.rsplit(",", 2)[0])  # all but the timing-free counters
    native, black_box = (statistics.median(times[e]) for e in times)
    print(
        f"## KS training, native against black box: l0-poly-td3, {args.episodes} episodes of "
        f"{args.steps} steps, {args.updates} updates per episode, medians of {args.repeats}"
    )
    print()
    print("| path | wall s | episodes / s | ratio to native |")
    print("|---|---:|---:|---:|")
    for name, seconds in (("native", native), ("black box", black_box)):
        print(
            f"| {name} | {seconds:.2f} | {args.episodes / seconds:.2f} | {native / seconds:.2f}x |"
        )
    same = metrics["ks"] == metrics["ks-black-box"] and len(metrics["ks"]) == 1
    print()
    print(f"same training (last metrics row) on both paths: {'yes' if same else 'NO'}")
    print()

    rates: dict[str, list[float]] = {}
    for _ in range(args.repeats):
        for label, workers in (
            ("in process", 0),
            ("1 worker", 1),
            ("2 workers", 2),
            ("4 workers", 4),
        ):
            rates.setdefault(label, []).append(worker_rate(slow_entry.env_id, workers))
    base = statistics.median(rates["1 worker"])
    print(
        f"## A simulator that waits 20 ms a step: 8 sub-envs, one 50-step episode, medians "
        f"of {args.repeats}"
    )
    print()
    print("| backend | control steps / s | ratio to 1 worker |")
    print("|---|---:|---:|")
    for label, values in rates.items():
        rate = statistics.median(values)
        print(f"| {label} | {rate:.1f} | {rate / base:.2f}x |")


if __name__ == "__main__":
    main()
