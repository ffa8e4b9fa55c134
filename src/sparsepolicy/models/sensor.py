"""Sensor models: the dynamics of what a task's env shows, identified from its transitions.

An external task (a user's simulator, a gymnasium env) has no state the product can read, only
its observation. A *sensor model* is a one-step map of the observation itself, with its last
``delays`` values and actions (a delay embedding: a few sensors of a PDE are not a state, and
their past stands in for the modes they miss)::

    s_{n+1} = s_n + Theta(s_n, a_n, s_{n-1}, a_{n-1}, ..., s_{n-d}, a_{n-d}, mu) Xi,

``Theta`` a polynomial library of the product (:class:`~sparsepolicy.policies.PolynomialLibrary`,
one powers matrix for the features, their names and the printed equations), affine in the
parameters (so the model extends past the parameters it saw, as the laws do), ``Xi`` sparse
by thresholded least squares (the regressor's rule,
:func:`~sparsepolicy.policies.regression.thresholded_least_squares`).

Where the task has a layout whose windows centre once on every sensor (each sensor is one
actuator's own ``m0``: KS's and every collocated lattice's), the map is one shared by all
sensors, as the shared law is by all actuators: sensor ``j``'s change is a function of the
window around it, the actions at those window sensors' actuators and the local parameters.
That is the law's own equivariant form, fitted on ``Ns`` times as many rows as each global
output. Otherwise each sensor has its own map of every observation entry, action and parameter.

The model's state is ``h_n = [s_n, s_{n-1} .. s_{n-d}, a_{n-1} .. a_{n-d}]``. Before an
episode the observation is taken to have been its first value and the actions zero; the fit
pads the first steps of each recorded episode the same way, so the model is fitted on the
convention it starts from.

The costs the env reports are fitted as a constant plus a weighted sum of squares, ``c1`` of
the observation's entries and ``c2`` of the action's, every weight nonnegative
(nonnegative least squares): exact where a cost is a mean square of them, and bounded below
everywhere, so that a law trained in the model cannot earn a negative cost by driving the
model where no data were (a free quadratic fit of KS's ``c1`` had linear terms, and the laws
trained in it blew up).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.optimize
import torch

from sparsepolicy.policies import PolynomialLibrary
from sparsepolicy.policies.regression import thresholded_least_squares

__all__ = [
    "SensorData",
    "SensorFit",
    "SensorModel",
    "identify_sensor_model",
    "own_column",
    "shared_windows",
]


@dataclass(frozen=True)
class SensorData:
    """Transitions of a task at its control steps, in the product's units.

    Attributes:
        observations: The env's own observation entries ``s_n``, ``(N, Ns)`` (no parameters).
        next_observations: ``s_{n+1}``, ``(N, Ns)``.
        actions: The product's actions ``(N, Na)`` in ``[-1, 1]``.
        mu: The physical parameters of each transition's episode, ``(N, P)``.
        state_cost: ``c1`` of each step, ``(N,)``.
        action_cost: ``c2`` of each step, ``(N,)``.
        starts: Every episode's first observation, ``(E, Ns)``: where a model episode starts.
        history: ``(N, d (Ns + Na))``: ``[s_{n-1} .. s_{n-d}, a_{n-1} .. a_{n-d}]`` of each
            transition, padded before its episode (see the module docstring); ``d = 0``: empty.
    """

    observations: np.ndarray
    next_observations: np.ndarray
    actions: np.ndarray
    mu: np.ndarray
    state_cost: np.ndarray
    action_cost: np.ndarray
    starts: np.ndarray
    history: np.ndarray

    def __len__(self) -> int:
        return self.observations.shape[0]

    @property
    def states(self) -> np.ndarray:
        """The model states ``h_n`` of the transitions, ``(N, Ns + d (Ns + Na))``."""
        return np.concatenate([self.observations, self.history], axis=1)


#: The name of a window's own sensor, the one at its actuator (the product's layouts' name).
OWN_SENSOR = "m0"


def own_column(window_names: Sequence[str]) -> int:
    """The window entry a shared sensor model predicts: the one named ``m0`` (the sensor at
    the actuator, in the product's layouts), else the first."""
    names = tuple(window_names)
    return names.index(OWN_SENSOR) if OWN_SENSOR in names else 0


def shared_windows(
    sensor_windows: np.ndarray | None, window_names: Sequence[str], n_sensors: int
) -> np.ndarray | None:
    """Each sensor's actuator where every sensor is exactly one window's own entry
    (:func:`own_column`; the own column a permutation of the sensors), else ``None``:
    ``owner (Ns,)`` with ``sensor_windows[owner[j], own] == j``."""
    if sensor_windows is None or len(sensor_windows) != n_sensors:
        return None
    own = np.asarray(sensor_windows)[:, own_column(window_names)]
    if not np.array_equal(np.sort(own), np.arange(n_sensors)):
        return None
    owner = np.empty(n_sensors, np.int64)
    owner[own] = np.arange(n_sensors)
    return owner


@dataclass(frozen=True, eq=False)
class SensorModel:
    """A sensor model (see the module docstring): data, JSON-serialisable by :meth:`to_dict`.

    Attributes:
        observation_names: ``Ns`` identifiers of the observation entries.
        action_names: ``Na`` identifiers of the action entries.
        parameter_names: ``P`` identifiers of the parameters.
        obs_scale: ``(P,)``: the model sees ``mu / obs_scale``, as the laws do.
        degree: Total degree of the state model's library.
        delays: Past observations and actions the map reads (``d``).
        coefficients: ``(F, outputs)``: one output per sensor, or one shared output.
        cost_coefficients: ``(1 + Ns + Na, 2)``: ``c1`` and ``c2`` on ``1``, the squared
            observation entries and the squared actions, all ``>= 0`` (``c1``'s on the
            actions and ``c2``'s on the observations 0).
        windows: ``(Na, W)`` sensor windows of a shared model (``None``: per-sensor maps).
        window_names: ``W`` names of a window's entries.
        parameter_weights: ``(Na, K, P)`` local parameter features of a shared model
            (``q_i = weights[i] @ (mu / obs_scale)``).
        local_parameter_names: ``K`` names of those features.
        bound: Largest ``|s|`` of a model state that is not blown up.
        peak_costs: The largest ``c1`` and ``c2`` of a state within ``bound``: a blown-up
            model episode is charged as a PDE's is (``reward_bound``).
        action_low, action_high: ``(Na,)`` the env's action box (its laws print its units).
        starts: ``(E, Ns)`` observations a model episode starts from.
        real_steps: Control steps of the true env the model cost.
    """

    observation_names: tuple[str, ...]
    action_names: tuple[str, ...]
    parameter_names: tuple[str, ...]
    obs_scale: np.ndarray
    degree: int
    delays: int
    coefficients: np.ndarray
    cost_coefficients: np.ndarray
    bound: float
    peak_costs: tuple[float, float]
    starts: np.ndarray
    action_low: np.ndarray
    action_high: np.ndarray
    windows: np.ndarray | None = None
    window_names: tuple[str, ...] = ()
    parameter_weights: np.ndarray | None = None
    local_parameter_names: tuple[str, ...] = ()
    real_steps: int = 0
    _built: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)

    @property
    def n_sensors(self) -> int:
        return len(self.observation_names)

    @property
    def n_actuators(self) -> int:
        return len(self.action_names)

    @property
    def shared(self) -> bool:
        return self.windows is not None

    # ----------------------------------------------------------------------- the libraries
    @property
    def library(self) -> PolynomialLibrary:
        """The state model's library over :meth:`input_names`, affine in the parameters."""
        if "library" not in self._built:
            names = self.input_names
            n_parameters = len(self.local_parameter_names if self.shared else self.parameter_names)
            self._built["library"] = _library(names, self.degree, n_parameters)
        return self._built["library"]

    @property
    def cost_names(self) -> list[str]:
        """The costs' features: ``1``, then the squares of the entries and of the actions."""
        return ["1", *(f"{n}^2" for n in self.observation_names + self.action_names)]

    @property
    def input_names(self) -> tuple[str, ...]:
        """The state library's variables: a window's sensors, their actuators' actions
        (``a_<name>``), then the same ``1 .. d`` steps ago (``<name>_1``), then the local
        parameters; or every entry and action, now and ``1 .. d`` steps ago, and the
        parameters."""
        names: tuple[str, ...] = ()
        for lag in range(self.delays + 1):
            suffix = f"_{lag}" if lag else ""  # m0_1: m0 one control step ago
            if self.shared:
                names += tuple(f"{n}{suffix}" for n in self.window_names)
                names += tuple(f"a_{n}{suffix}" for n in self.window_names)
            else:
                names += tuple(f"{n}{suffix}" for n in self.observation_names + self.action_names)
        return names + (self.local_parameter_names if self.shared else self.parameter_names)

    # ------------------------------------------------------------------------------ stepping
    def _tensors(self, like: torch.Tensor) -> dict[str, torch.Tensor]:
        key = ("tensors", like.dtype, like.device)
        if key not in self._built:
            t = {
                "xi": torch.as_tensor(self.coefficients, dtype=like.dtype, device=like.device),
                "zeta": torch.as_tensor(
                    self.cost_coefficients, dtype=like.dtype, device=like.device
                ),
                "scale": torch.as_tensor(self.obs_scale, dtype=like.dtype, device=like.device),
            }
            if self.shared:  # sensor j's window is its actuator's; then those sensors' actuators
                owner = shared_windows(self.windows, self.window_names, self.n_sensors)
                window = self.windows[owner]
                t["windows"] = torch.as_tensor(window, device=like.device)
                t["actuators"] = torch.as_tensor(owner[window], device=like.device)
                t["weights"] = torch.as_tensor(
                    self.parameter_weights[owner], dtype=like.dtype, device=like.device
                )  # (Ns, K, P)
            self._built[key] = t
        return self._built[key]

    @property
    def state_size(self) -> int:
        """Entries of the model state ``h``: ``Ns + d (Ns + Na)``."""
        return self.n_sensors + self.delays * (self.n_sensors + self.n_actuators)

    def initial_state(self, s: torch.Tensor) -> torch.Tensor:
        """The state ``(B, state_size)`` of first observations ``(B, Ns)``: the observation
        repeated into the past, the past actions zero."""
        past = s.new_zeros((s.shape[0], self.delays * self.n_actuators))
        return torch.cat([s.repeat(1, self.delays + 1), past], dim=1)

    def _lags(self, h: torch.Tensor, a: torch.Tensor) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """``[(s_{n-l}, a_{n-l}) for l = 0 .. d]`` of the state ``h`` and the action ``a``."""
        ns, na, d = self.n_sensors, self.n_actuators, self.delays
        past = h[:, ns * (d + 1) :]
        return [(h[:, :ns], a)] + [
            (h[:, ns * lag : ns * (lag + 1)], past[:, na * (lag - 1) : na * lag])
            for lag in range(1, d + 1)
        ]

    def inputs(self, h: torch.Tensor, a: torch.Tensor, mu: torch.Tensor) -> torch.Tensor:
        """The state library's inputs: ``(B, Ns, n_inputs)`` shared, ``(B, n_inputs)`` else.

        Args:
            h: Model states ``(B, state_size)`` (observations, without delays).
            a: The product's actions ``(B, Na)``.
            mu: Physical parameters ``(B, P)``.
        """
        t = self._tensors(h)
        observed = mu / t["scale"]
        if not self.shared:
            parts = [x for pair in self._lags(h, a) for x in pair]
            return torch.cat([*parts, observed], dim=-1)
        parts = [x for s, u in self._lags(h, a) for x in (s[:, t["windows"]], u[:, t["actuators"]])]
        local = torch.einsum("jkp,bp->bjk", t["weights"], observed)
        return torch.cat([*parts, local], dim=-1)

    def observation(self, h: torch.Tensor) -> torch.Tensor:
        """The observations ``(B, Ns)`` of states ``h``."""
        return h[:, : self.n_sensors]

    def step(self, h: torch.Tensor, a: torch.Tensor, mu: torch.Tensor) -> torch.Tensor:
        """The next states ``(B, state_size)`` (differentiable in every argument)."""
        change = self.library.combine(self.inputs(h, a, mu), self._tensors(h)["xi"])
        s = self.observation(h)
        after = s + (change[..., 0] if self.shared else change)
        if not self.delays:
            return after
        ns, na, d = self.n_sensors, self.n_actuators, self.delays
        past = h[:, ns * (d + 1) :]
        return torch.cat([after, h[:, : ns * d], a, past[:, : na * (d - 1)]], dim=1)

    def costs(
        self, h: torch.Tensor, a: torch.Tensor, mu: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The model's ``c1`` and ``c2`` ``(B,)`` of the step from ``h`` under ``a``."""
        both = _cost_features(self.observation(h), a) @ self._tensors(h)["zeta"]
        return both[:, 0], both[:, 1]

    def step_numpy(
        self, h: np.ndarray, a: np.ndarray, mu: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`step` and :meth:`costs` of float64 arrays ``(B, .)``: ``(next, c1, c2)``."""
        with torch.no_grad():
            args = [torch.as_tensor(np.asarray(x, np.float64)) for x in (h, a, mu)]
            c1, c2 = self.costs(*args)
            return self.step(*args).numpy(), c1.numpy(), c2.numpy()

    # ------------------------------------------------------------------------------ reading
    def equations(self, precision: int = 4) -> list[str]:
        """The model as text: one line per sensor (or the one shared line, ``m0' - m0 =``),
        then ``c1 =`` and ``c2 =``; terms largest coefficient first."""
        names = self.library.feature_names()
        targets = (
            (self.window_names[own_column(self.window_names)],)
            if self.shared
            else self.observation_names
        )
        lines = [
            f"{y}' - {y} = {_sum(self.coefficients[:, j], names, precision)}"
            for j, y in enumerate(targets)
        ]
        for j, y in enumerate(("c1", "c2")):
            lines.append(f"{y} = {_sum(self.cost_coefficients[:, j], self.cost_names, precision)}")
        return lines

    @property
    def n_terms(self) -> int:
        """Nonzero coefficients of the state model."""
        return int(np.count_nonzero(self.coefficients))

    def costing(self, real_steps: int) -> SensorModel:
        """The same model, its identification counted as ``real_steps`` control steps."""
        return SensorModel(**{**self._fields(), "real_steps": int(real_steps)})

    def _fields(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__ if k != "_built"}

    def to_dict(self) -> dict[str, Any]:
        """The model as JSON-serialisable data (:meth:`from_dict` reads it back)."""
        return {
            k: v.tolist() if isinstance(v, np.ndarray) else (list(v) if isinstance(v, tuple) else v)
            for k, v in self._fields().items()
        }

    @classmethod
    def from_dict(cls, record: dict[str, Any]) -> SensorModel:
        """The model :meth:`to_dict` wrote (lists back to arrays and tuples)."""
        arrays = {
            "obs_scale",
            "coefficients",
            "cost_coefficients",
            "starts",
            "windows",
            "action_low",
            "action_high",
            "parameter_weights",
        }
        out = {}
        for k, v in record.items():
            if k in arrays:
                out[k] = None if v is None else np.asarray(v, np.int64 if k == "windows" else float)
            elif isinstance(v, list):
                out[k] = tuple(v)
            else:
                out[k] = v
        return cls(**out)


def _library(names: Sequence[str], degree: int, n_parameters: int) -> PolynomialLibrary:
    """A polynomial library whose last ``n_parameters`` inputs enter affinely."""
    n = len(names)
    return PolynomialLibrary(
        n,
        degree,
        input_names=names,
        parameter_inputs=range(n - n_parameters, n),
        parameter_degree=1 if n_parameters else None,
    ).double()


def _cost_features(s, a):
    """``[1, s^2, a^2]`` of ``(B, Ns)`` and ``(B, Na)`` (torch or numpy)."""
    if isinstance(s, torch.Tensor):
        return torch.cat([torch.ones_like(s[:, :1]), s.square(), a.square()], dim=1)
    return np.concatenate([np.ones_like(s[:, :1]), s**2, a**2], axis=1)


def _sum(coefficients: np.ndarray, names: Sequence[str], precision: int) -> str:
    order = np.argsort(-np.abs(coefficients), kind="stable")
    parts = []
    for f in order:
        c = coefficients[f]
        if c == 0:
            continue
        sign = ("-" if c < 0 else "") if not parts else ("- " if c < 0 else "+ ")
        term = "" if names[f] == "1" else f" {names[f]}"
        parts.append(f"{sign}{abs(c):.{precision}g}{term}")
    return " ".join(parts) or "0"


@dataclass(frozen=True)
class SensorFit:
    """A sensor model and how well it explains its own data.

    Attributes:
        model: The model.
        residual: Relative RMS residual of the observation's change on the fitted data
            (``||fit - change|| / ||change||``).
        cost_residual: The same for ``c1``, relative to its spread.
    """

    model: SensorModel
    residual: float
    cost_residual: float


def identify_sensor_model(
    data: SensorData,
    *,
    observation_names: Sequence[str],
    action_names: Sequence[str],
    parameter_names: Sequence[str],
    obs_scale: np.ndarray,
    sensor_windows: np.ndarray | None = None,
    window_names: Sequence[str] = (),
    parameter_weights: np.ndarray | None = None,
    local_parameter_names: Sequence[str] = (),
    degree: int = 2,
    delays: int = 0,
    tolerance: float = 0.01,
    shared: bool = True,
    action_low: np.ndarray | None = None,
    action_high: np.ndarray | None = None,
    bound_factor: float = 3.0,
) -> SensorFit:
    """Fit a sensor model to ``data`` (see the module docstring).

    Args:
        data: Transitions of the task.
        observation_names, action_names, parameter_names: The task's identifiers.
        obs_scale: ``(P,)`` scale of the observed parameters.
        sensor_windows: The task's layout windows ``(Na, W)``; a shared model where every
            sensor is one window's own entry (:func:`shared_windows`), else ignored.
        window_names: ``W`` names of a window's entries.
        parameter_weights: ``(Na, K, P)`` local parameter features of the layout.
        local_parameter_names: ``K`` names of those.
        degree: Total degree of the state library.
        delays: Past observations and actions the map reads; ``data.history`` must hold
            that many.
        shared: One map shared by the sensors where the layout allows (else one per sensor).
        tolerance: Smallest RMS contribution of a kept term, relative to the target's std.
        action_low, action_high: The env's action box (default ``[-1, 1]``).
        bound_factor: A model state blows up beyond this times the data's largest ``|s|``
            (and may cost up to its square times the data's largest ``c1``).

    Raises:
        ValueError: Fewer transitions than the library has features.
    """
    n_sensors, n_actuators = data.observations.shape[1], data.actions.shape[1]
    owner = shared_windows(sensor_windows, window_names, n_sensors) if shared else None
    model = SensorModel(
        observation_names=tuple(observation_names),
        action_names=tuple(action_names),
        parameter_names=tuple(parameter_names),
        obs_scale=np.asarray(obs_scale, np.float64),
        degree=int(degree),
        delays=int(delays),
        coefficients=np.zeros((0, 0)),
        cost_coefficients=np.zeros((0, 0)),
        bound=float(bound_factor * np.abs(data.observations).max()),
        peak_costs=(
            float(bound_factor**2 * data.state_cost.max()),
            float(data.action_cost.max()),
        ),
        starts=np.asarray(data.starts, np.float64),
        action_low=np.asarray(-1.0 if action_low is None else action_low, float)
        * np.ones(n_actuators),
        action_high=np.asarray(1.0 if action_high is None else action_high, float)
        * np.ones(n_actuators),
        windows=None if owner is None else np.asarray(sensor_windows, np.int64),
        window_names=tuple(window_names) if owner is not None else (),
        parameter_weights=None if owner is None else np.asarray(parameter_weights, np.float64),
        local_parameter_names=tuple(local_parameter_names) if owner is not None else (),
    )
    if data.history.shape[1] != delays * (n_sensors + n_actuators):
        raise ValueError(
            f"the data hold {data.history.shape[1]} history entries; delays={delays} needs "
            f"{delays * (n_sensors + n_actuators)}"
        )
    h, a, mu = (
        torch.as_tensor(x, dtype=torch.float64) for x in (data.states, data.actions, data.mu)
    )
    with torch.no_grad():
        theta = model.library(model.inputs(h, a, mu)).numpy()
    change = data.next_observations - data.observations
    if model.shared:  # every sensor a row of the one map
        theta = theta.reshape(-1, theta.shape[-1])
        change = change.reshape(-1, 1)
    if theta.shape[0] < theta.shape[1]:
        raise ValueError(
            f"{theta.shape[0]} rows cannot fit the {theta.shape[1]} features of a degree-"
            f"{degree} sensor model; collect more control steps"
        )
    xi = thresholded_least_squares(theta, change, tolerance)
    # c1 on the squared observations, c2 on the squared actions: a state cost read off
    # the actions too would charge the actions for the states random actuation led to
    cost_theta = _cost_features(data.observations, data.actions)
    zeta = np.zeros((cost_theta.shape[1], 2))
    for j, (columns, cost) in enumerate(
        [
            (np.arange(1 + n_sensors), data.state_cost),
            (np.r_[0, 1 + n_sensors + np.arange(n_actuators)], data.action_cost),
        ]
    ):
        zeta[columns, j] = scipy.optimize.nnls(cost_theta[:, columns], cost)[0]
    residual = float(np.linalg.norm(theta @ xi - change) / np.linalg.norm(change))
    c1 = data.state_cost
    cost_residual = float(
        np.linalg.norm(cost_theta @ zeta[:, 0] - c1) / max(np.linalg.norm(c1 - c1.mean()), 1e-300)
    )
    fitted = SensorModel(**{**model._fields(), "coefficients": xi, "cost_coefficients": zeta})
    return SensorFit(fitted, residual, cost_residual)
