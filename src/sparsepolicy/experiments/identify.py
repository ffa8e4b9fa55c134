"""Identify a field model of a PDE from a few of its episodes, and say how good it is.

The data are what the issue's protocol allows: episodes on the training grid only, half of
them uncontrolled and half under uniformly random actions (so that the actuation gain is seen);
the model's errors are taken on held-out episodes of the training box, never the test sets
(shared/SPEC.md section 10). The real control steps used are counted and written with the
model.
"""

from __future__ import annotations

import dataclasses
import functools
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from sparsepolicy._atomic import atomic_write_text
from sparsepolicy.envs import (
    DifferentiableControl,
    PDEEntry,
    PeriodicGrid,
    make_vec,
    pde_entry,
    register_pde,
)
from sparsepolicy.envs.identified import IdentifiedPDE
from sparsepolicy.envs.solvers import make_solver
from sparsepolicy.experiments.rollout import run_episodes
from sparsepolicy.models import FieldData, FieldFit, identify_field_model

__all__ = [
    "Identification",
    "collect_field_data",
    "identify",
    "load_model",
    "one_step_error",
    "register_model",
    "save_identification",
]

#: Seeds of the identification episodes and of the held-out ones (apart from evaluation's).
DATA_SEED, HOLDOUT_SEED = 4_100, 4_200


def collect_field_data(
    env: str, control_steps: int, num_envs: int = 8, seed: int = DATA_SEED
) -> FieldData:
    """``control_steps`` transitions of ``env``'s states: ``num_envs`` episodes of
    ``control_steps // num_envs`` steps on training-grid parameters (drawn with ``seed``),
    the first half uncontrolled, the second under actions uniform in ``[-1, 1]``; transitions
    from a blown-up state are dropped.

    Raises:
        ValueError: ``env`` is an external task (no state), or fewer steps than envs.
    """
    entry = pde_entry(env)
    if entry.is_task:
        raise ValueError(f"{env!r} is an external task: a field model needs the env's state")
    steps = control_steps // num_envs
    if steps < 1:
        raise ValueError(f"control_steps must be at least num_envs={num_envs}; got {control_steps}")
    rng = np.random.default_rng(seed)
    grid = entry.pde.parameters.grid_points()
    mu = grid[rng.choice(len(grid), num_envs)]
    random_rows = np.arange(num_envs) >= num_envs // 2
    vec = make_vec(entry.env_id, num_envs, autoreset_mode="Disabled", max_episode_steps=steps)

    def policy(obs: np.ndarray) -> np.ndarray:
        noise = rng.uniform(-1.0, 1.0, (num_envs, entry.pde.n_actuators))
        return np.where(random_rows[:, None], noise, 0.0)

    episodes = run_episodes(vec, policy, seed=seed, mu=mu, record=True)
    data = FieldData.from_episodes(episodes.states, episodes.actions, episodes.mu)
    bound = entry.pde.blowup_bound  # a NaN compares False: a non-finite state is dropped too
    ok = (np.abs(data.states).max(axis=1) <= bound) & (
        np.abs(data.next_states).max(axis=1) <= bound
    )
    return FieldData(data.states[ok], data.next_states[ok], data.actions[ok], data.mu[ok])


def one_step_error(model: IdentifiedPDE, data: FieldData) -> float:
    """The model's relative RMS error over one control step from the true states under the
    true actions, ``||y_model - y_true|| / ||y_true - y||`` over ``data``'s transitions: the
    error relative to the change the step makes (0: exact; 1: no better than standing
    still); ``inf`` where the model blows up."""
    solver = make_solver(model.default_solver, model, model.solvers)
    control = DifferentiableControl(model, solver)
    with torch.no_grad():
        terms = control.terms(torch.as_tensor(data.mu, dtype=torch.float64))
        state = control.state(model.grid.forward(torch.as_tensor(data.states)))
        step = control.step(state, torch.as_tensor(data.actions), terms)
    predicted = step.state.y.numpy()
    if not np.all(np.isfinite(predicted)):
        return float("inf")  # the model blows up: a term the data did not pin down
    change = np.linalg.norm(data.next_states - data.states)
    return float(np.linalg.norm(predicted - data.next_states) / change)


@dataclass(frozen=True)
class Identification:
    """A fitted model with what it was fitted on and how it does on held-out episodes.

    Attributes:
        env: The PDE the data came from.
        fit: The field model and its fit; ``fit.pde.real_steps`` counts every real control
            step spent on it (fit and held-out episodes).
        one_step_error: Held-out error of one control step from true states, relative to
            the step's change (:func:`one_step_error`).
    """

    env: str
    fit: FieldFit
    one_step_error: float

    @property
    def real_steps(self) -> int:
        """Control steps of the true env the model cost."""
        return self.fit.pde.real_steps

    def to_dict(self) -> dict[str, Any]:
        return {
            "env": self.env,
            "model": self.fit.pde.to_dict(),
            "fit": {
                "modes": self.fit.modes.tolist(),
                "residual": self.fit.residual,
                "explained": self.fit.explained,
                "unexplained_level": self.fit.unexplained_level,
                "contributions": self.fit.contributions,
                "one_step_error": self.one_step_error,
            },
            "equation": self.fit.equation(),
        }

    def report(self) -> str:
        """What ``sparsepolicy identify`` prints."""
        fit = self.fit
        verdict = (
            "explained"
            if fit.explained
            else f"NOT explained: the data hold a term outside the library (residual above "
            f"{fit.unexplained_level:g})"
        )
        return "\n".join(
            [
                fit.equation(),
                f"from {self.real_steps} real control steps of {self.env}; "
                + (
                    f"linear, each of {len(fit.modes)} modes' one-step multiplier read exactly "
                    if fit.linear
                    else f"fitted on the {len(fit.modes)} modes the control step resolves "
                )
                + f"({_ranges(fit.modes)}): residual {fit.residual:.4f}, {verdict}",
                f"held-out one-step error {self.one_step_error:.2e} of the step's change"
                + (
                    " (the model blows up within one step)" if self.one_step_error == np.inf else ""
                ),
            ]
        )


def _ranges(modes: np.ndarray) -> str:
    """``0-5, 9`` for modes 0, 1, 2, 3, 4, 5, 9."""
    runs, start = [], modes[0]
    for a, b in zip(modes, [*modes[1:], None], strict=True):
        if b != a + 1:
            runs.append(f"{start}" if start == a else f"{start}-{a}")
            start = b
    return ", ".join(runs)


def identify(
    env: str, control_steps: int = 2000, num_envs: int = 8, seed: int = 0, **fit_options: Any
) -> Identification:
    """Spend ``control_steps`` real control steps of ``env`` on a field model: seven eighths
    fit it (:func:`collect_field_data`, :func:`~sparsepolicy.models.identify_field_model`),
    one eighth, from other episodes, measures it (:func:`one_step_error`).

    Args:
        env: A registered PDE with a state (not an external task).
        control_steps: Real control steps in all.
        num_envs: Episodes of the fit, run side by side.
        seed: Offset of the data's seeds (each seed its own episodes).
        **fit_options: For :func:`~sparsepolicy.models.identify_field_model`.
    """
    entry = pde_entry(env)
    if not entry.is_task and not isinstance(entry.pde.grid, PeriodicGrid):
        raise ValueError(f"field models are 1-D; {env!r} has a 2-D grid")
    held_out = control_steps // 8
    data = collect_field_data(env, control_steps - held_out, num_envs, DATA_SEED + seed)
    fit = identify_field_model(pde_entry(env).pde, data, **fit_options)
    holdout = collect_field_data(env, held_out, num_envs, HOLDOUT_SEED + seed)
    spent = len(data) + len(holdout)
    fit = dataclasses.replace(fit, pde=fit.pde.costing(spent))
    return Identification(env, fit, one_step_error(fit.pde, holdout))


def save_identification(identification: Identification, path: str | Path) -> Path:
    """Write ``model.json`` (atomically) under the directory ``path``; returns its path."""
    out = Path(path)
    out.mkdir(parents=True, exist_ok=True)
    target = out / "model.json"
    atomic_write_text(target, json.dumps(identification.to_dict(), indent=2) + "\n")
    return target


def register_model(model: IdentifiedPDE, env: str, name: str | None = None) -> PDEEntry:
    """Register ``model`` (a field model of ``env``) as a PDE, with ``env``'s presets and
    ``"auto"`` values, so that every trainer runs inside it: ``train(preset("fast", name))``.
    Default name ``<env>-model``; an entry of that name is replaced."""
    source = pde_entry(env)
    name = name or f"{env}-model"
    return register_pde(
        name,
        functools.partial(_the_model, model),
        presets=source.presets,
        auto=source.auto,
        env_id=f"sparsepolicy/{name}-v0",
        replace=True,
    )


def _the_model(model: IdentifiedPDE) -> IdentifiedPDE:
    return model


def load_model(path: str | Path) -> IdentifiedPDE:
    """The :class:`IdentifiedPDE` of a ``model.json`` (or the directory holding one)."""
    file = Path(path)
    file = file / "model.json" if file.is_dir() else file
    record = json.loads(file.read_text())
    model = record["model"]
    return IdentifiedPDE(
        pde_entry(record["env"]).pde,
        model["coefficients"],
        gain=model["gain"],
        forcing_modes=model["forcing_modes"],
        real_steps=model["real_steps"],
        forcing_is_increment=model.get("forcing_is_increment", False),  # a file before it
    )
