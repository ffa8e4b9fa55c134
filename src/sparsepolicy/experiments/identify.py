"""Identify a model of a PDE's or a task's dynamics from a few of its episodes, and say how
good it is: a field model (:mod:`sparsepolicy.models.field`) where the env has a state, a
sensor model (:mod:`sparsepolicy.models.sensor`) of the observation where it has none (an
external task).

The data are what the issue's protocol allows: episodes on the training grid only, half of
them uncontrolled and half under uniformly random actions (so that the actuation gain is seen);
the model's errors are taken on held-out episodes of the training box, never the test sets
(shared/SPEC.md section 10). The real control steps used are counted and written with the
model. Beside the one-step error, every identification reports its held-out *rollout* error:
the model run freely from a held-out episode's first state under that episode's actions.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import io
import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from sparsepolicy._atomic import atomic_write_bytes, atomic_write_text
from sparsepolicy.envs import (
    ExternalTask,
    PDEEntry,
    is_registered,
    make_vec,
    pde_entry,
    register_pde,
    register_resolver,
)
from sparsepolicy.envs.identified import IdentifiedPDE
from sparsepolicy.experiments.rollout import run_episodes
from sparsepolicy.models import (
    FieldData,
    FieldFit,
    SensorData,
    SensorFit,
    SensorModel,
    SensorModelTask,
    identify_field_model,
    identify_sensor_model,
    sensor_model_task,
)
from sparsepolicy.models.field import step_error, stepper

__all__ = [
    "Identification",
    "Recording",
    "collect_field_data",
    "collect_sensor_data",
    "identify",
    "identify_from",
    "load_model",
    "load_recording",
    "model_file_entry",
    "one_step_error",
    "record_episodes",
    "register_model",
    "rollout_errors",
    "save_identification",
    "save_recording",
]

#: Seeds of the identification episodes and of the refits' (apart from evaluation's).
DATA_SEED, REFIT_SEED = 4_100, 4_300

#: An identification adds one held-out episode per this many of its fit (at least one).
HOLDOUT_EVERY = 8


#: Std of the exploration noise on half of a refit's episodes (the law's own actions are the
#: other half).
EXPLORATION = 0.3

#: Control steps after which the held-out rollout error is reported (and the episode's end).
ROLLOUT_HORIZONS = (1, 10)

#: The held-out rollouts start at this many states along each held-out episode, side by side.
ROLLOUT_STARTS = 8


@dataclass(frozen=True)
class Recording:
    """Episodes of an env in lockstep, as identification reads them.

    Attributes:
        fields: What the model predicts, ``(T + 1, n, D)``: the states (``info["state"]``) of
            a PDE, the env's own observation entries of a task (initial first).
        actions: ``(T, n, Na)`` in ``[-1, 1]``.
        state_cost: ``c1`` of every step, ``(T, n)``.
        action_cost: ``c2`` of every step, ``(T, n)``.
        valid: ``(T, n)``: the transition's episode was alive and neither end blew up.
        alive: ``(T, n)``: the episode took the step (a real control step spent).
        mu: ``(n, P)`` physical parameters.
    """

    fields: np.ndarray
    actions: np.ndarray
    state_cost: np.ndarray
    action_cost: np.ndarray
    valid: np.ndarray
    alive: np.ndarray
    mu: np.ndarray

    @property
    def real_steps(self) -> int:
        """The control steps the episodes took."""
        return int(self.alive.sum())

    def pieces(self, n: int) -> Recording:
        """Each episode cut into ``n`` consecutive pieces of ``T // n`` steps (the rest
        dropped), the pieces side by side as episodes of their own: a held-out episode's
        rollouts start at ``n`` of its states."""
        length = self.actions.shape[0] // n

        def split(a: np.ndarray, extra: int) -> np.ndarray:  # fields: a state more than steps
            return np.concatenate([a[j * length : (j + 1) * length + extra] for j in range(n)], 1)

        arrays = {
            f.name: split(getattr(self, f.name), int(f.name == "fields"))
            for f in dataclasses.fields(Recording)
            if f.name != "mu"
        }
        return Recording(**arrays, mu=np.concatenate([self.mu] * n))

    def episodes(self, index: np.ndarray) -> Recording:
        """The recording of the episodes (columns) ``index`` alone."""
        return Recording(
            **{
                f.name: getattr(self, f.name)[index if f.name == "mu" else (slice(None), index)]
                for f in dataclasses.fields(Recording)
            }
        )


def record_episodes(
    env: str,
    control_steps: int,
    num_envs: int = 8,
    seed: int = DATA_SEED,
    law: Callable[[np.ndarray], np.ndarray] | None = None,
    actuated: np.ndarray | None = None,
) -> Recording:
    """``num_envs`` episodes of ``control_steps // num_envs`` steps of ``env`` on
    training-grid parameters (drawn with ``seed``, each grid point once before any twice).
    Without a ``law`` the first half run uncontrolled, the second under actions uniform in
    ``[-1, 1]``; with one (a refit's data, where the law now takes the flow) the first half
    under the law, the second under the law plus Gaussian noise of std :data:`EXPLORATION`
    (clipped to ``[-1, 1]``). ``actuated``, ``(num_envs,)`` bool, names the rows of that
    second half instead of the later half of the rows.

    Raises:
        ValueError: Fewer steps than envs.
    """
    entry = pde_entry(env)
    steps = control_steps // num_envs
    if steps < 1:
        raise ValueError(f"control_steps must be at least num_envs={num_envs}; got {control_steps}")
    task = entry.pde if entry.is_task else None
    rng = np.random.default_rng(seed)
    grid = entry.pde.parameters.grid_points()
    # every grid point once before any twice: a held-out episode has a parameter of its own
    rounds = -(-num_envs // len(grid))
    mu = grid[np.concatenate([rng.permutation(len(grid)) for _ in range(rounds)])[:num_envs]]
    random_rows = np.arange(num_envs) >= num_envs // 2 if actuated is None else actuated
    vec = make_vec(entry.env_id, num_envs, autoreset_mode="Disabled", max_episode_steps=steps)

    def policy(obs: np.ndarray) -> np.ndarray:
        shape = (num_envs, entry.pde.n_actuators)
        if law is None:
            return np.where(random_rows[:, None], rng.uniform(-1.0, 1.0, shape), 0.0)
        noise = np.where(random_rows[:, None], rng.normal(0.0, EXPLORATION, shape), 0.0)
        return np.clip(np.asarray(law(obs), np.float64) + noise, -1.0, 1.0)

    out: dict[str, list] = {k: [] for k in ("fields", "actions", "c1", "c2", "alive")}

    def on_step(step) -> None:
        if task is not None:  # a task's field is its own observation entries
            if not out["fields"]:
                out["fields"].append(step.obs[:, : task.n_sensors].astype(np.float64))
            out["fields"].append(step.next_obs[:, : task.n_sensors].astype(np.float64))
        out["actions"].append(np.asarray(step.action, np.float64))
        out["c1"].append(np.asarray(step.info["state_cost"], np.float64))
        out["c2"].append(np.asarray(step.info["action_cost"], np.float64))
        out["alive"].append(step.alive.copy())

    episodes = run_episodes(vec, policy, seed=seed, mu=mu, on_step=on_step, record=task is None)
    vec.close()
    fields = np.stack(out["fields"]) if task is not None else episodes.states
    # a NaN compares False: a non-finite state is dropped too
    finite = np.abs(fields).max(axis=2) <= (np.inf if task else entry.pde.blowup_bound)
    alive = np.stack(out["alive"])
    return Recording(
        fields,
        np.stack(out["actions"]),
        np.stack(out["c1"]),
        np.stack(out["c2"]),
        alive & finite[:-1] & finite[1:],
        alive,
        np.asarray(episodes.mu, np.float64),
    )


def save_recording(recording: Recording, path: str | Path) -> None:
    """Write ``recording`` to ``path`` (``.npz``, atomically)."""
    buffer = io.BytesIO()
    np.savez(buffer, **{f.name: getattr(recording, f.name) for f in dataclasses.fields(Recording)})
    atomic_write_bytes(path, buffer.getvalue())


def load_recording(path: str | Path) -> Recording:
    """The :class:`Recording` :func:`save_recording` wrote (arrays only: no code runs)."""
    with np.load(path, allow_pickle=False) as arrays:
        return Recording(**{f.name: arrays[f.name] for f in dataclasses.fields(Recording)})


def collect_field_data(
    env: str, control_steps: int, num_envs: int = 8, seed: int = DATA_SEED
) -> FieldData:
    """``control_steps`` transitions of ``env``'s states (:func:`record_episodes`);
    transitions from or to a blown-up state are dropped.

    Raises:
        ValueError: ``env`` is an external task (no state), or fewer steps than envs.
    """
    if pde_entry(env).is_task:
        raise ValueError(f"{env!r} is an external task: a field model needs the env's state")
    return _field_data(record_episodes(env, control_steps, num_envs, seed))


def _field_data(recording: Recording) -> FieldData:
    data = FieldData.from_episodes(recording.fields, recording.actions, recording.mu)
    ok = recording.valid.reshape(-1)
    return FieldData(data.states[ok], data.next_states[ok], data.actions[ok], data.mu[ok])


def collect_sensor_data(
    env: str, control_steps: int, num_envs: int = 8, seed: int = DATA_SEED, delays: int = 0
) -> SensorData:
    """``control_steps`` transitions of a task's observations and costs
    (:func:`record_episodes`), with every episode's first observation and each transition's
    ``delays`` past observations and actions."""
    return _sensor_data(record_episodes(env, control_steps, num_envs, seed), delays)


def _sensor_data(recording: Recording, delays: int = 0) -> SensorData:
    fields, actions = recording.fields, recording.actions
    t, n = actions.shape[:2]
    ok = recording.valid.reshape(-1)

    def flat(x: np.ndarray) -> np.ndarray:
        return x.reshape(t * n, *x.shape[2:])[ok]

    # before its episode an observation was its first value and the actions zero
    past_fields = [fields[np.maximum(np.arange(t) - lag, 0)] for lag in range(1, delays + 1)]
    padded = np.concatenate([np.zeros((delays, *actions.shape[1:])), actions])
    past_actions = [padded[delays - lag : delays - lag + t] for lag in range(1, delays + 1)]
    history = np.concatenate([*past_fields, *past_actions, np.zeros((t, n, 0))], axis=2)
    return SensorData(
        observations=flat(fields[:-1]),
        next_observations=flat(fields[1:]),
        actions=flat(actions),
        mu=np.broadcast_to(recording.mu[None], (t, *recording.mu.shape)).reshape(t * n, -1)[ok],
        state_cost=flat(recording.state_cost),
        action_cost=flat(recording.action_cost),
        starts=fields[0],
        history=flat(history),
    )


def _stepper(model: IdentifiedPDE | SensorModelTask):
    """``(start, step, observe)`` of a model, on float64 arrays: the state of first fields
    ``(B, D)``, the next state of a state, actions ``(B, Na)`` and ``mu (B, P)``, and a
    state's field (a sensor model's state holds its past)."""
    if isinstance(model, SensorModelTask):
        sensors = model.model

        def start(y: np.ndarray) -> np.ndarray:
            return sensors.initial_state(torch.as_tensor(y)).numpy()

        def step(h: np.ndarray, a: np.ndarray, mu: np.ndarray) -> np.ndarray:
            return sensors.step_numpy(h, a, mu)[0]

        return start, step, lambda h: h[:, : sensors.n_sensors]
    return (lambda y: y), stepper(model), (lambda y: y)


def one_step_error(model: IdentifiedPDE | SensorModelTask, data: FieldData | SensorData) -> float:
    """The model's relative RMS error over one control step from the true states (a task's:
    observations, with their past) under the true actions, ``||y_model - y_true|| /
    ||y_true - y||`` over ``data``'s transitions: the error relative to the change the step
    makes (0: exact; 1: no better than standing still); ``inf`` where the model blows up."""
    _, step, observe = _stepper(model)
    if isinstance(data, SensorData):
        y, after, state = data.observations, data.next_observations, data.states
    else:
        y, after = data.states, data.next_states
        state = y
    return step_error(observe(step(state, data.actions, data.mu)), y, after)


def rollout_errors(
    model: IdentifiedPDE | SensorModelTask,
    recording: Recording,
    horizons: tuple[int, ...] = ROLLOUT_HORIZONS,
) -> dict[int, float]:
    """The model run freely from each recorded episode's first state under its actions:
    ``{h: median over episodes of ||y_model(h) - y_true(h)|| / ||y_true(h)||}`` after ``h``
    control steps, for each of ``horizons`` within the episodes and their end (``inf`` where
    the model blew up). Episodes that blew up before ``h`` are left out of ``h``."""
    t = recording.actions.shape[0]
    start, step, observe = _stepper(model)
    state = start(recording.fields[0])
    out = {}
    valid = np.cumprod(recording.valid, axis=0).astype(bool)  # valid up to and with step n
    with np.errstate(all="ignore"):
        for n in range(1, t + 1):
            state = step(state, recording.actions[n - 1], recording.mu)
            if n in horizons or n == t:
                rows = valid[n - 1]
                truth = recording.fields[n][rows]
                y = observe(state)[rows]
                error = np.linalg.norm(y - truth, axis=1) / np.linalg.norm(truth, axis=1)
                out[n] = float(np.median(np.where(np.isfinite(error), error, np.inf)))
    return out


@dataclass(frozen=True)
class Identification:
    """A fitted model with what it was fitted on and how it does on held-out episodes.

    Attributes:
        env: The PDE or task the data came from.
        fit: The field model's fit (a PDE) or the sensor model's (a task).
        model: What runs: the :class:`IdentifiedPDE`, or the :class:`SensorModelTask`;
            ``model.real_steps`` counts every real control step spent on it (fit and
            held-out episodes).
        one_step_error: Held-out error of one control step from true states, relative to
            the step's change (:func:`one_step_error`).
        rollout_errors: Held-out error of the free rollout after so many control steps,
            relative to the true state (:func:`rollout_errors`).
        data: The recordings the model was fitted on (a refit adds one).
        holdout: The held-out recording it was measured on.
    """

    env: str
    fit: FieldFit | SensorFit
    model: IdentifiedPDE | SensorModelTask
    one_step_error: float
    rollout_errors: dict[int, float]
    data: tuple[Recording, ...] = field(default=(), repr=False, compare=False)
    holdout: Recording | None = field(default=None, repr=False, compare=False)

    @property
    def real_steps(self) -> int:
        """Control steps of the true env the model cost."""
        return self.model.real_steps

    @property
    def kind(self) -> str:
        return "sensor" if isinstance(self.fit, SensorFit) else "field"

    def equations(self) -> list[str]:
        """The model as text: the field model's ``y_t = ...``, or the sensor model's lines."""
        if isinstance(self.fit, SensorFit):
            return self.fit.model.equations()
        return [self.fit.equation()]

    def to_dict(self) -> dict[str, Any]:
        errors = {
            "one_step_error": self.one_step_error,
            "rollout_errors": {str(h): e for h, e in self.rollout_errors.items()},
        }
        if isinstance(self.fit, SensorFit):
            fit = {
                "residual": self.fit.residual,
                "cost_residual": self.fit.cost_residual,
                **errors,
            }
            model = self.model.model.to_dict()
        else:
            fit = {
                "modes": self.fit.modes.tolist(),
                "residual": self.fit.residual,
                "explained": self.fit.explained,
                "unexplained_level": self.fit.unexplained_level,
                "contributions": self.fit.contributions,
                **errors,
            }
            model = self.model.to_dict()
        return {
            "env": self.env,
            "kind": self.kind,
            "model": model,
            "fit": fit,
            "equation": "\n".join(self.equations()),
            "report": self.report(),
        }

    def report(self) -> str:
        """What ``sparsepolicy identify`` (and ``sparsepolicy model``) prints."""
        fit, own_step = self.fit, ""
        if isinstance(fit, SensorFit):
            m = fit.model
            form = (
                f"one map shared by the {m.n_sensors} sensors, on the window "
                f"({', '.join(m.window_names)})"
                if m.shared
                else f"a map per sensor of all {m.n_sensors} entries"
            )
            how = (
                f"a sensor model (degree {m.degree}, {m.delays} delays, {form}; {m.n_terms} "
                f"terms): residual "
                f"{fit.residual:.4f}, c1's {fit.cost_residual:.4f}"
            )
        else:
            verdict = (
                "explained"
                if fit.explained
                else f"NOT explained: the data hold a term outside the library (residual above "
                f"{fit.unexplained_level:g})"
            )
            how = (
                f"linear, each of {len(fit.modes)} modes' one-step multiplier read exactly "
                if fit.linear
                else f"fitted on the {len(fit.modes)} modes the control step resolves "
            ) + f"({_mode_set(fit.pde.grid, fit.modes)})"
            if fit.refined:
                how += ", then refined through the model's own control step"
            how += f": residual {fit.residual:.4f}, {verdict}"
            if fit.pde.solver_substeps is not None:  # the errors below are of the model's step
                own_step = f", on the model's {fit.pde.solver_substeps} solver sub-steps"
        rollout = ", ".join(f"{e:.2e} after {h}" for h, e in self.rollout_errors.items())
        return "\n".join(
            [
                *self.equations(),
                f"from {self.real_steps} real control steps of {self.env}; {how}",
                f"held-out one-step error {self.one_step_error:.2e} of the step's change"
                + own_step
                + (
                    " (the model blows up within one step)" if self.one_step_error == np.inf else ""
                ),
                f"held-out rollout error (of the state's size, median of {ROLLOUT_STARTS} starts "
                f"along each held-out episode): {rollout} control steps",
            ]
        )


def _mode_set(grid, modes: np.ndarray) -> str:
    """How a fit's modes print: ``0-5, 9`` for modes 0, 1, 2, 3, 4, 5, 9 of a 1-D grid;
    ``|k| from 0.286 to 1.46`` on 2-D, whose flat indices say nothing."""
    if grid.ndim == 1:
        return _ranges(modes)
    size = np.sqrt(-grid.laplacian[modes])
    return f"|k| from {size.min():.3g} to {size.max():.3g}"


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
    """Spend ``control_steps`` real control steps of ``env`` on a model: ``num_envs``
    episodes fit it and one more per :data:`HOLDOUT_EVERY` of them measures it
    (:func:`one_step_error`, :func:`rollout_errors`), all side by side in one recording
    (:func:`record_episodes`: one warm-up; the held-out ones last, actuated). A PDE gets a
    field model (:func:`~sparsepolicy.models.identify_field_model`), an external task a
    sensor model (:func:`~sparsepolicy.models.identify_sensor_model`, shared by the sensors
    where the task's layout allows).

    Args:
        env: A registered PDE (1-D or 2-D) or task.
        control_steps: Real control steps in all.
        num_envs: Episodes of the fit, run side by side.
        seed: Offset of the data's seeds (each seed its own episodes).
        **fit_options: For the fit (``tolerance``; a sensor model's ``degree`` and
            ``delays``).

    Raises:
        ValueError: Fewer steps than episodes.
    """
    held_out = -(-num_envs // HOLDOUT_EVERY)
    if control_steps < num_envs + held_out:
        raise ValueError(
            f"control_steps must be at least {num_envs + held_out}, a step for each of the "
            f"num_envs={num_envs} episodes and {held_out} held out; got {control_steps}"
        )
    rows = np.arange(num_envs + held_out)
    held = rows >= num_envs
    actuated = held | (rows >= num_envs // 2)  # the fit's later half, and the held-out ones
    recording = record_episodes(env, control_steps, len(rows), DATA_SEED + seed, actuated=actuated)
    data, holdout = recording.episodes(~held), recording.episodes(held)
    return identify_from(env, [data], holdout, **fit_options)


def identify_from(
    env: str, data: Sequence[Recording], holdout: Recording, **fit_options: Any
) -> Identification:
    """The model of ``env`` fitted on every recording of ``data`` and measured on
    ``holdout``; its cost is the real steps of all of them. :func:`identify` is this on one
    recording of a few episodes; a refit adds the episodes its law ran."""
    entry = pde_entry(env)
    spent = sum(r.real_steps for r in data) + holdout.real_steps
    if entry.is_task:
        delays = fit_options.get("delays", 0)
        joined = _join([_sensor_data(r, delays) for r in data])
        fit = _fit_sensor_model(entry.pde, joined, **fit_options)
        model = sensor_model_task(fit.model.costing(spent), entry.pde)
        test = _sensor_data(holdout, delays)
    else:
        joined = _join([_field_data(r) for r in data])
        fit = identify_field_model(entry.pde, joined, **fit_options)
        fit = dataclasses.replace(fit, pde=fit.pde.costing(spent))
        model = fit.pde
        test = _field_data(holdout)
    return Identification(
        env,
        fit,
        model,
        one_step_error(model, test),
        rollout_errors(model, holdout.pieces(ROLLOUT_STARTS)),
        tuple(data),
        holdout,
    )


def _join(parts):
    """One :class:`FieldData` or :class:`SensorData` of several, their rows stacked."""
    kind = type(parts[0])
    return kind(
        **{
            f.name: np.concatenate([getattr(p, f.name) for p in parts])
            for f in dataclasses.fields(kind)
        }
    )


def _fit_sensor_model(task: ExternalTask, data: SensorData, **options: Any) -> SensorFit:
    """:func:`~sparsepolicy.models.identify_sensor_model` in ``task``'s names, layout and
    action box."""
    names = task.signal_names
    layout = None if task.layout is None else task.layout.local_layout(task)
    return identify_sensor_model(
        data,
        observation_names=names[: task.n_sensors],
        action_names=task.law_action_names,
        parameter_names=task.parameters.names,
        obs_scale=task.parameters.obs_scale,
        sensor_windows=None if layout is None else layout.sensor_windows,
        window_names=() if layout is None else layout.window_names,
        parameter_weights=None if layout is None else layout.parameters.weights,
        local_parameter_names=() if layout is None else layout.parameters.names,
        action_low=task.action_low,
        action_high=task.action_high,
        **options,
    )


def save_identification(identification: Identification, path: str | Path) -> Path:
    """Write ``model.json`` (atomically) under the directory ``path``; returns its path."""
    out = Path(path)
    out.mkdir(parents=True, exist_ok=True)
    target = out / "model.json"
    atomic_write_text(target, json.dumps(identification.to_dict(), indent=2) + "\n")
    return target


def register_model(
    model: IdentifiedPDE | SensorModelTask,
    env: str,
    name: str | None = None,
    env_id: str | None = None,
) -> PDEEntry:
    """Register ``model`` (a field model of the PDE ``env``, or a sensor model of the task
    ``env``) with ``env``'s presets and ``"auto"`` values, so that every trainer runs inside
    it: ``train(preset("fast", name))``. Default name ``<env>-model``, default id
    ``sparsepolicy/<name>-v0``; an entry of that name is replaced."""
    source = pde_entry(env)
    name = name or f"{env}-model"
    return register_pde(
        name,
        functools.partial(_the_model, model),
        presets=source.presets,
        auto=source.auto,
        env_id=env_id or f"sparsepolicy/{name}-v0",
        replace=True,
    )


def model_file_entry(name: str) -> PDEEntry | None:
    """The entry of a saved model (``--env runs/x/model.json``, or the directory holding
    one), registered under the file's absolute path, so that a resumed run, a sweep's
    workers and ``evaluate`` find it again by that name; ``None`` for a name that is no
    model file (the registry's resolver, :func:`~sparsepolicy.envs.register_resolver`).

    Raises:
        ValueError: A ``.json`` file that is not a saved model.
    """
    path = Path(name)
    file = path / "model.json" if path.is_dir() else path
    if file.suffix != ".json" or not file.is_file():
        return None
    resolved = str(file.resolve())
    if is_registered(resolved):
        return pde_entry(resolved)
    try:
        model = load_model(file)
    except (KeyError, TypeError, json.JSONDecodeError) as err:
        raise ValueError(
            f"{file} is not a saved model (sparsepolicy identify --out, or a model-based "
            f"run's model.json): {type(err).__name__}: {err}"
        ) from err
    source = json.loads(file.read_text())["env"]
    digest = hashlib.sha1(resolved.encode()).hexdigest()[:12]
    return register_model(model, source, resolved, env_id=f"sparsepolicy/model-file-{digest}-v0")


register_resolver(model_file_entry)


def _the_model(model):
    return model


def load_model(path: str | Path) -> IdentifiedPDE | SensorModelTask:
    """The model of a ``model.json`` (or the directory holding one): an
    :class:`IdentifiedPDE`, or a sensor model's :class:`SensorModelTask`."""
    file = Path(path)
    file = file / "model.json" if file.is_dir() else file
    record = json.loads(file.read_text())
    model = record["model"]
    source = pde_entry(record["env"]).pde
    if record.get("kind") == "sensor":
        return sensor_model_task(SensorModel.from_dict(model), source)
    return IdentifiedPDE.from_dict(source, model)
