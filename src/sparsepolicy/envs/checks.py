"""``check_pde``: what a user runs on their own PDE before training on it.

It builds the PDE's environments the way training does and checks, over whole episodes, what
the rest of the pipeline relies on: the attributes and shapes, float32 observations, seeded
determinism, the reward bound, and that neither the uncontrolled system nor the system driven
by the largest actions (all actuators at +1, or all at -1) blows up at the edges of the
training box and at the test points. It finishes with gymnasium's own ``check_env``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from gymnasium.utils.env_checker import check_env

from sparsepolicy.envs.core import BatchedControl
from sparsepolicy.envs.env import ParametricPDEEnv, build_control
from sparsepolicy.envs.pde import ParametricPDE
from sparsepolicy.envs.registry import pde_entry

__all__ = ["PDECheckError", "check_pde"]


class PDECheckError(ValueError):
    """A PDE failed :func:`check_pde`; the message lists every failed check."""


def check_pde(
    pde: ParametricPDE | str,
    max_episode_steps: int | None = None,
    constant_actions: Sequence[float] = (0.0, 1.0, -1.0),
) -> None:
    """Check that ``pde`` is ready for training; raise with every failure listed.

    Args:
        pde: The PDE, or a registered name / ``"module:Factory"``.
        max_episode_steps: Check shorter episodes than the PDE's time line (default: the
            whole episode, as training runs it).
        constant_actions: The constant actions (every actuator at that value) that must not
            blow up over an episode: the uncontrolled system and the largest actions of both
            signs by default. Drop one only for a PDE where that blow-up is the physics
            (Fisher-KPP: a sustained negative source drives the logistic term to -inf).

    Raises:
        PDECheckError: Naming each failed check (and the parameter and action it failed at).
        TypeError, ValueError: The PDE cannot be built (a missing attribute, a bad shape).
    """
    if isinstance(pde, str):
        pde = pde_entry(pde).make()
    pde.validate()
    space = pde.parameters
    grid = space.grid_points()
    mus = np.array([grid[0], grid[-1], *space.test_points.values()], dtype=np.float64)
    labels = ["training box, low corner", "training box, high corner", *space.test_points]
    failures: list[str] = []

    control = build_control(pde, len(mus), max_episode_steps=max_episode_steps)
    obs, _ = control.reset(np.arange(len(mus)), _generators(len(mus)), list(mus))
    expected = (len(mus), pde.n_sensors + space.dim)
    if obs.shape != expected or obs.dtype != np.float32:
        failures.append(f"observation: expected float32 {expected}, got {obs.dtype} {obs.shape}")
    bound = pde.reward_bound()
    if not np.isfinite(bound) or bound <= 0:
        failures.append(f"reward_bound() must be finite and > 0, got {bound}")
    for value in constant_actions:
        name = "zero action" if value == 0 else f"all {value:+g}"
        action = np.full((len(mus), pde.n_actuators), value, np.float32)
        first = _episode(control, mus, action)
        again = _episode(control, mus, action)
        if not all(np.array_equal(a, b, equal_nan=True) for a, b in zip(first, again, strict=True)):
            failures.append(f"{name}: two episodes with the same seed differ (not deterministic)")
        rewards, blowup, states = first
        for i in np.flatnonzero(blowup):
            peak = float(np.nanmax(np.abs(states[i]))) if np.isfinite(states[i]).any() else "nan"
            failures.append(
                f"{name}: blows up at {labels[i]} mu={mus[i].tolist()} (max |y| reached "
                f"{peak}; blowup_bound={pde.blowup_bound:g})"
            )
        fine = ~blowup
        if (rewards[:, fine] < -bound * (1 + 1e-9)).any():
            failures.append(f"{name}: a step's reward is below -reward_bound() = {-bound:.4g}")
    try:
        env = ParametricPDEEnv(pde, max_episode_steps=max_episode_steps)
        check_env(env, skip_render_check=True)
    except Exception as err:  # gymnasium raises assertion and other errors
        failures.append(f"gymnasium check_env: {type(err).__name__}: {err}")
    if failures:
        raise PDECheckError(f"{type(pde).__name__} failed check_pde:\n- " + "\n- ".join(failures))


def _generators(n: int) -> list[np.random.Generator]:
    return [np.random.default_rng(seed) for seed in range(n)]


def _episode(
    control: BatchedControl, mus: np.ndarray, action: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One seeded episode of a constant action, each row until it ends (a blown-up row is not
    stepped on): rewards ``(T, B)`` (0 after the end), whether each row blew up ``(B,)``, and
    the last states ``(B, Nx)``."""
    rows = np.arange(len(mus))
    rngs = _generators(len(mus))
    _, info = control.reset(rows, rngs, list(mus))
    states, rewards = info["state"].copy(), []
    blowup = np.zeros(len(mus), bool)
    while rows.size:
        _, reward, terminated, truncated, info = control.step(
            rows, action[rows], [rngs[i] for i in rows]
        )
        full = np.zeros(len(mus))
        full[rows] = reward
        rewards.append(full)
        states[rows] = info["state"]
        blowup[rows] = terminated
        rows = rows[~(terminated | truncated)]
    return np.array(rewards), blowup, states
