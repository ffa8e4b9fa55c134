"""The README's figure: KS at its interpolation test point, uncontrolled and under a learned law.

Run from the repository root: ``python docs/make_figures.py``. It trains ``l0-local-td3`` (seed 1,
``default`` preset) into ``runs/docs-figure`` (a rerun resumes or reuses that run), then rolls out
the zero action and the run's selected policy at ``mu = 0.121`` from the evaluation's reset seed
and writes ``docs/assets/ks_control.png``.
"""

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from sparsepolicy.cli import main
from sparsepolicy.envs import make_vec, pde_entry
from sparsepolicy.experiments.evaluate import EVAL_SEED, load_run_policy
from sparsepolicy.experiments.figures import space_time_panel
from sparsepolicy.experiments.rollout import run_episodes

RUN = Path("runs/docs-figure")
OUT = Path(__file__).parent / "assets" / "ks_control.png"


def zero_action(obs: np.ndarray) -> np.ndarray:
    """The uncontrolled PDE: ``(n, 9)`` observations to ``(n, 8)`` zero actions."""
    return np.zeros((obs.shape[0], 8), np.float32)


def rollout(policy, mu: float) -> tuple[np.ndarray, float]:
    """States ``(T + 1, Nx)`` and mean c1 of one KS episode at ``mu`` under ``policy``."""
    env = make_vec(pde_entry("ks").env_id, 1, autoreset_mode="Disabled")
    episodes = run_episodes(env, policy, seed=EVAL_SEED, mu=np.array([[mu]]), record=True)
    steps = int(episodes.steps[0])
    return episodes.states[: steps + 1, 0], float(episodes.c1[0])


def main_figure() -> Path:
    """Train (or reuse) the run, then draw both space-time plots on one colour scale."""
    done = (RUN / "config.json").exists()
    train = ["--resume", str(RUN)] if done else ["--env", "ks", "--agent", "l0-local-td3"]
    if main(["train", *train, *([] if done else ["--seed", "1", "--out", str(RUN)])]) != 0:
        raise SystemExit("training failed")
    learned, actor, _ = load_run_policy(RUN, "selected")
    mu, pde = 0.121, pde_entry("ks").pde
    panels = [("zero action (uncontrolled)", *rollout(zero_action, mu))]
    law = f"l0-local-td3, one {actor.active_terms().count}-term law for all 8 actuators"
    panels.append((law, *rollout(learned, mu)))
    lim = max(float(np.abs(y).max()) for _, y, _ in panels)
    fig, axes = plt.subplots(1, 2, figsize=(9, 2.6), sharey=True, constrained_layout=True)
    for ax, (title, y, c1) in zip(axes, panels, strict=True):
        im = space_time_panel(ax, y, pde, lim)
        ax.set_title(f"{title}: mean c1 = {c1:.3f}", fontsize=9)
        ax.set_xlabel("t")
    axes[0].set_ylabel(f"x   (KS, mu = {mu})")
    fig.colorbar(im, ax=axes, pad=0.01, label="y(x, t)")
    OUT.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(OUT, dpi=90)
    return OUT


if __name__ == "__main__":
    print(f"wrote {main_figure()}")
