"""Can a layout hold a PDE at its target state? Hidden unstable modes of the linearisation.

The task of every PDE here is to hold the state at 0. Near 0 the controlled PDE is the linear
system ``y' = A y + B a`` read by ``m = C y`` (``C`` the point sensors, ``B`` the actuator
shapes). An unstable mode of ``A`` that every sensor reads as 0 (``C v = 0`` for its
eigenvector ``v``) or that no actuator reaches (``w^H B = 0`` for its left eigenvector ``w``)
keeps growing under *any* feedback of these sensors to these actuators, learned or not, static
or dynamic, shared or per actuator (the Popov-Belevitch-Hautus test: a linear system is
stabilisable by output feedback only if its unstable modes are observable and controllable;
for the PDE, no smooth law makes 0 a stable state, as the closed loop's linearisation keeps the
mode's eigenvalue). Such a mode is a property of the layout, found here before any training.

``A`` is not written down: :func:`linear_modes` differentiates one control step of the PDE's
own solver at the zero state (central differences of every unit field, zero forcing and zero
action), so that a user's PDE is checked through the same protocol as the built-in ones. The
growth rate of an eigenvalue ``lambda`` of that map is ``log |lambda| / T``, ``T`` the control
interval. A PDE with bilinear actuation (``u y``) has no linear input at ``y = 0``, and a law's
value there changes the linearisation itself (``u(0) y``): the counts are those at zero action,
and nothing is reported hidden.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from sparsepolicy.envs.pde import ParametricPDE
from sparsepolicy.envs.solvers import make_solver

__all__ = ["LinearModes", "linear_modes", "step_jacobian"]

# eigenvalues of the step map within this relative distance are one (symmetric) eigenspace
_CLUSTER_TOLERANCE = 1e-6
# a direction of an orthonormal eigenspace basis is hidden below this singular value of its
# sensor readings (or of its reach by unit-norm actuator shapes); observable ones are >= 1e-3
_HIDDEN_TOLERANCE = 1e-6
# a mode is unstable above this growth rate per time unit (a neutral mean mode has rate 0)
_GROWTH_TOLERANCE = 1e-6


@dataclass(frozen=True)
class LinearModes:
    """The unstable modes of a PDE's linearisation at 0, one parameter, and what hides them.

    Attributes:
        mu: The parameter ``(p,)``.
        growth_rates: Growth rate per time unit of each unstable direction, fastest first,
            ``(n_unstable,)`` (a complex pair counts twice, as its two real directions).
        unseen: Per unstable direction, whether it lies in its eigenspace's part that every
            sensor reads as 0, ``(n_unstable,)`` bool.
        unreached: Per unstable direction, whether no actuator reaches it, ``(n_unstable,)``
            bool (all ``True`` for bilinear actuation, at zero action).
        bilinear: The actuation is bilinear (``u y``): a law's value at 0 then changes the
            linearisation itself, so neither test decides and nothing counts as hidden.
    """

    mu: np.ndarray
    growth_rates: np.ndarray
    unseen: np.ndarray
    unreached: np.ndarray
    bilinear: bool

    @property
    def hidden(self) -> np.ndarray:
        """Per unstable direction: unseen or unreached, so that no feedback moves it (none
        for bilinear actuation, see ``bilinear``)."""
        return (self.unseen | self.unreached) & (not self.bilinear)

    @property
    def fastest_hidden(self) -> float:
        """The largest growth rate of a hidden direction (0 when none is hidden)."""
        return float(self.growth_rates[self.hidden].max()) if self.hidden.any() else 0.0


def step_jacobian(pde: ParametricPDE, mu: Sequence[float], chunk: int = 512) -> np.ndarray:
    """The derivative of one control step at ``y = 0``, zero forcing and zero action.

    Central differences of the PDE's default solver along every unit field (exact for a
    quadratic nonlinearity up to rounding), ``chunk`` fields per batch.

    Args:
        pde: The PDE.
        mu: Its parameter ``(p,)``.
        chunk: Fields stepped together.

    Returns:
        ``J`` with ``J[:, i]`` the response to unit field ``i``, ``(n_points, n_points)``.
    """
    mu = pde.parameters.validate(mu, "mu")
    solver = make_solver(pde.default_solver, pde, tuple(pde.solvers))
    n, grid = pde.grid.n_points, pde.grid
    mu_row = torch.as_tensor(mu, dtype=torch.float64)[None, :]
    L, flux_scale = pde.linear_symbol(mu_row), pde.flux_scale(mu_row)
    # a step of y = 0 by eps would leave a quadratic term 1e-12 below a linear one of 1e-6
    eps = 1e-6
    columns = []
    for start in range(0, n, chunk):
        count = min(chunk, n - start)
        units = np.zeros((count, n))
        units[np.arange(count), start + np.arange(count)] = 1.0
        fields = torch.as_tensor(np.concatenate([eps * units, -eps * units]))
        forcing = torch.zeros(len(fields), grid.n_modes, dtype=torch.complex128)
        _, y = solver.advance(
            grid.forward(fields), L, forcing, pde.timeline.steps_per_action, flux_scale
        )
        plus, minus = y[: len(units)], y[len(units) :]
        columns.append(((plus - minus) / (2.0 * eps)).numpy())
    return np.concatenate(columns).T


def _clusters(values: np.ndarray, indices: np.ndarray) -> list[np.ndarray]:
    """``indices`` of ``values``, largest modulus first, grouped by relative distance
    ``_CLUSTER_TOLERANCE``."""
    groups: list[list[int]] = []
    for i in indices[np.argsort(-np.abs(values[indices]))]:
        for group in groups:
            ref = values[group[0]]
            if abs(values[i] - ref) <= _CLUSTER_TOLERANCE * max(1.0, abs(ref)):
                group.append(i)
                break
        else:
            groups.append([i])
    return [np.array(g) for g in groups]


def _real_span(vectors: np.ndarray) -> np.ndarray:
    """An orthonormal basis ``(n, d)`` of the real span of complex ``vectors`` ``(n, k)``:
    a complex pair's eigenvectors span its real and imaginary parts."""
    both = np.concatenate([vectors.real, vectors.imag], axis=1)
    u, singular, _ = np.linalg.svd(both, full_matrices=False)
    return u[:, singular > 1e-8 * singular.max()]


def _hidden_directions(image: np.ndarray) -> int:
    """How many directions of an orthonormal basis ``(n, d)`` a map sends to 0, from their
    image ``(k, d)``: ``d`` minus its rank."""
    singular = np.linalg.svd(image, compute_uv=False)
    return image.shape[1] - int(np.sum(singular > _HIDDEN_TOLERANCE))


def linear_modes(pde: ParametricPDE, mu: Sequence[float]) -> LinearModes:
    """The unstable modes of ``pde`` at 0 for parameter ``mu`` and whether the layout sees
    and reaches them (module docstring).

    Args:
        pde: The PDE, with its sensors and actuators.
        mu: Its parameter ``(p,)``.

    Returns:
        The :class:`LinearModes`, one entry per unstable real direction.
    """
    jacobian = step_jacobian(pde, mu)
    interval = pde.timeline.dt * pde.timeline.steps_per_action
    values, right = np.linalg.eig(jacobian)
    # the rows of right^-1 are the left eigenvectors, paired with the same eigenvalues
    left = np.linalg.inv(right).conj().T
    sensors = np.asarray(pde.sensor_indices)
    shapes = np.asarray(pde.actuators, dtype=np.float64)
    shapes = shapes / np.linalg.norm(shapes, axis=1, keepdims=True)
    bilinear = pde.actuation == "bilinear"
    growth = np.log(np.abs(values)) / interval
    # a complex pair counts once, at its eigenvalue of positive imaginary part
    upper = values.imag >= -_CLUSTER_TOLERANCE * np.maximum(1.0, np.abs(values))
    rates, unseen, unreached = [], [], []
    for group in _clusters(values, np.flatnonzero((growth > _GROWTH_TOLERANCE) & upper)):
        span, left_span = _real_span(right[:, group]), _real_span(left[:, group])
        d = span.shape[1]
        n_unseen = _hidden_directions(span[sensors])
        n_unreached = d if bilinear else _hidden_directions(shapes @ left_span)
        rates += [float(growth[group[0]])] * d
        unseen += [k < n_unseen for k in range(d)]
        unreached += [k < n_unreached for k in range(d)]
    return LinearModes(
        mu=np.asarray(mu, dtype=np.float64),
        growth_rates=np.asarray(rates),
        unseen=np.asarray(unseen, dtype=bool),
        unreached=np.asarray(unreached, dtype=bool),
        bilinear=bilinear,
    )
