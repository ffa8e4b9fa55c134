"""``check_pde``: what a user runs on their own PDE before training on it.

Two layers. :func:`definition_failures` evaluates, before any time step, everything a PDE
supplies (initial condition, linear symbol, forcing, flux and its multipliers, actuators,
sensors, parameter space, the local layout's parameter weights) at the corners of the training
box and at the test points, and names each piece that has the wrong shape, is not finite or
raises; ``train``, ``sweep`` and ``evaluate`` refuse a PDE that fails it
(:func:`require_valid_definition`). :func:`check_pde` then builds the PDE's environments the
way training does and checks, over whole episodes, what the rest of the pipeline relies on:
float32 observations, seeded determinism, the reward bound, and that neither the uncontrolled
system nor the system driven by the largest actions (all actuators at +1, or all at -1) blows
up at the edges of the training box and at the test points. It finishes with gymnasium's own
``check_env``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch
from gymnasium.utils.env_checker import check_env

from sparsepolicy.envs.core import BatchedControl
from sparsepolicy.envs.env import ParametricPDEEnv, build_control
from sparsepolicy.envs.errors import PDEBlowUp, PDECheckError
from sparsepolicy.envs.pde import ParametricPDE
from sparsepolicy.envs.registry import pde_entry
from sparsepolicy.envs.task import ExternalTask
from sparsepolicy.envs.task_checks import check_task, require_valid_task

__all__ = ["PDECheckError", "check_pde", "definition_failures", "require_valid_definition"]


def _checked_points(pde: ParametricPDE) -> tuple[np.ndarray, list[str]]:
    """The parameters every check runs at: the training box's corners and the test points."""
    space = pde.parameters
    grid = space.grid_points()
    mus = np.array([grid[0], grid[-1], *space.test_points.values()], dtype=np.float64)
    return mus, ["training box, low corner", "training box, high corner", *space.test_points]


def definition_failures(pde: ParametricPDE) -> list[str]:
    """What ``pde`` supplies that the solvers and environments cannot use, checked without a
    time step: one line per failure, naming the piece, its expected and actual shape, or the
    exception it raised.

    The parameter-dependent pieces are evaluated on the batch of :func:`_checked_points`
    (``B`` rows): ``linear_symbol`` must be ``(B or 1, n_modes)``, ``parametric_forcing`` and
    ``flux_scale`` ``None`` or ``(B or 1, n_modes)`` / ``(B or 1, 1)``, ``flux`` the shape of
    its input, ``nonlinearity`` and ``advection_speed`` those of a spectrum and of a row each,
    ``initial_condition`` ``(n_points,)``; every value finite.
    """
    try:
        mus, _ = _checked_points(pde)
    except Exception as err:
        return [f"parameters: the training grid or test points cannot be read ({err})"]
    failures: list[str] = []
    nx, n_modes, batch = pde.grid.n_points, pde.grid.n_modes, len(mus)
    mu = torch.as_tensor(mus)

    def check(name: str, compute: Callable[[], Any], shapes: Sequence[tuple[int, ...]]) -> Any:
        try:
            value = compute()
        except Exception as err:
            failures.append(f"{name} raised {type(err).__name__}: {err}")
            return None
        if value is None:
            if None not in shapes:
                failures.append(f"{name} returned None")
            return None
        array = np.asarray(value.numpy() if isinstance(value, torch.Tensor) else value)
        allowed = [s for s in shapes if s is not None]
        if array.shape not in allowed:
            wanted = " or ".join(str(s) for s in allowed) + (" or None" if None in shapes else "")
            failures.append(f"{name} must have shape {wanted}; got {array.shape}")
        elif array.dtype.kind not in "biufc" or not np.all(np.isfinite(array)):
            failures.append(f"{name} must be finite numbers; got {_describe(array)}")
        else:
            return array
        return None

    rng = np.random.default_rng(0)
    y0 = check("initial_condition(rng)", lambda: pde.initial_condition(rng), [(nx,)])
    if pde.grid.ndim == 2 and f"got {pde.grid.shape}" in (failures[-1] if failures else ""):
        failures[-1] += " (fields are flat on a 2-D grid: return field.ravel())"
    check("linear_symbol(mu)", lambda: pde.linear_symbol(mu), [(batch, n_modes), (1, n_modes)])
    check(
        "parametric_forcing(mu)",
        lambda: pde.parametric_forcing(mu),
        [None, (batch, n_modes), (1, n_modes)],
    )
    check("flux_scale(mu)", lambda: pde.flux_scale(mu), [None, (batch, 1), (1, 1)])
    if not pde.is_linear and y0 is not None:
        y = torch.as_tensor(np.tile(y0, (2, 1)))
        Y = pde.grid.forward(y)
        if pde.has_nonlinearity:
            check("nonlinearity(Y, y)", lambda: pde.nonlinearity(Y, y), [(2, n_modes)])
        else:
            check("flux_symbol", lambda: pde.flux_symbol, [(n_modes,)])
            check("flux(y)", lambda: pde.flux(y), [(2, nx)])
        check("advection_speed(Y, y)", lambda: pde.advection_speed(Y, y), [None, (2,)])
    check("observe(mu)", lambda: pde.parameters.observe(mus), [(batch, pde.parameters.dim)])
    weights = (pde.n_actuators, len(pde.local_parameters().names), pde.parameters.dim)
    check("local_parameters().weights", lambda: pde.local_parameters().weights, [weights])
    return failures


def _describe(array: np.ndarray) -> str:
    if array.dtype.kind not in "biufc":
        return f"dtype {array.dtype}"
    bad = ~np.isfinite(array)
    return f"{int(bad.sum())} of {array.size} values NaN or inf"


def require_valid_definition(pde: ParametricPDE | ExternalTask) -> None:
    """Refuse a PDE whose definition fails :func:`definition_failures` (a task: its
    ``task_definition_failures``), before any work.

    Raises:
        PDECheckError: Listing every failure.
    """
    if isinstance(pde, ExternalTask):
        require_valid_task(pde)
        return
    failures = definition_failures(pde)
    if failures:
        raise PDECheckError(_report(pde, failures))


def _report(pde: ParametricPDE, failures: list[str]) -> str:
    return f"{type(pde).__name__} failed check_pde:\n- " + "\n- ".join(failures)


def check_pde(
    pde: ParametricPDE | ExternalTask | str,
    max_episode_steps: int | None = None,
    constant_actions: Sequence[float] = (0.0, 1.0, -1.0),
) -> list[str]:
    """Check that ``pde`` is ready for training; raise with every failure listed.

    Args:
        pde: The PDE, or a registered name / ``"module:Factory"``; an external task is
            checked by :func:`~sparsepolicy.envs.task_checks.check_task`.
        max_episode_steps: Check shorter episodes than the PDE's time line (default: the
            whole episode, as training runs it).
        constant_actions: The constant actions (every actuator at that value) that must not
            blow up over an episode: the uncontrolled system and the largest actions of both
            signs by default. Drop one only for a PDE where that blow-up is the physics
            (Fisher-KPP: a sustained negative source drives the logistic term to -inf).

    Returns:
        What was checked, a line per check (``sparsepolicy check`` prints them).

    Raises:
        PDECheckError: Naming each failed check (and the parameter and action it failed at).
        TypeError, ValueError: The PDE cannot be built (a missing attribute, a bad shape).
    """
    if isinstance(pde, str):
        pde = pde_entry(pde).make()
    if isinstance(pde, ExternalTask):
        return check_task(pde, max_episode_steps, constant_actions)
    pde.validate()
    require_valid_definition(pde)  # nothing below can step a PDE that fails these
    space = pde.parameters
    mus, labels = _checked_points(pde)
    failures: list[str] = []
    steps = max_episode_steps or pde.timeline.n_control_steps
    checked = [
        "definition: initial condition, linear symbol, forcing, flux, actuators, sensors and "
        f"parameter space have their shapes and finite values at {len(mus)} parameters "
        f"({'; '.join(labels)})"
    ]

    control = build_control(pde, len(mus), max_episode_steps=max_episode_steps)
    try:
        obs, _ = control.reset(np.arange(len(mus)), _generators(len(mus)), list(mus))
    except PDEBlowUp as err:
        raise PDECheckError(_report(pde, [str(err)])) from err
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
        checked.append(
            f"{name}: two seeded episodes of {steps} control steps at each parameter: the "
            f"same, no blow-up, every reward >= -reward_bound() = {-bound:.4g}"
        )
    checked.append(f"observations: float32 {expected} (the sensors, then the parameters)")
    try:
        env = ParametricPDEEnv(pde, max_episode_steps=max_episode_steps)
        check_env(env, skip_render_check=True)
    except Exception as err:  # gymnasium raises assertion and other errors
        failures.append(f"gymnasium check_env: {type(err).__name__}: {err}")
    if failures:
        raise PDECheckError(_report(pde, failures))
    return [*checked, "gymnasium's check_env on its environment"]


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
