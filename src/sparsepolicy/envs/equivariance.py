"""The shifts that map a PDE's control problem onto itself, found from its layout data.

A periodic PDE with constant coefficients commutes with every shift of its domain; what breaks
the symmetry is where things are: the sensors, the actuators and the parametric forcing. A shift
``s`` is a symmetry of the control problem when it maps the sensors onto sensors, the actuators
onto actuators and the dynamics at a parameter ``mu`` onto the dynamics at ``signs * mu`` (KS:
a shift by ``L / 4`` turns the forcing ``mu cos(4 pi x / L)`` into ``-mu cos(..)``, so
``mu -> -mu``). Then every transition ``(o, a, r, o')`` of the env has an image
``(g o, g a, r, g o')`` that is a transition of the same env too: the state shifted, the
actions moved to the actuators they now sit at, the cost unchanged (``mean(y^2)`` and
``mean(u^2)`` do not see a shift).

:func:`layout_symmetries` takes the candidates from the layout (the offsets between actuator
centres, the only shifts that can map the actuators onto themselves, and the sign flips that
map the parameter box onto itself) and keeps those under which the PDE's own solver commutes,
checked on random fields and parameters: nothing about a PDE's symmetry is declared by hand.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import torch

from sparsepolicy.envs.pde import ParametricPDE
from sparsepolicy.envs.solvers import make_solver
from sparsepolicy.envs.symmetry import _shifted

__all__ = ["LayoutSymmetry", "layout_symmetries"]

#: Parameter draws and their fields on which a candidate must commute with the solver.
_CHECKS = 3


@dataclass(frozen=True)
class LayoutSymmetry:
    """A shift of the domain under which the control problem maps onto itself.

    The image of a transition reads ``obs'[i] = obs[sensor_source[i]]`` for the sensors, the
    observed parameters times ``parameter_signs``, ``a'[j] = a[actuator_source[j]]``, the same
    reward.

    Attributes:
        offset: The shift in grid cells, ``(ndim,)`` (``(dx, dy)`` in 2-D).
        length: The shift in length units, ``(ndim,)``.
        sensor_source: ``(Ns,)`` sensor numbers.
        actuator_source: ``(Na,)`` actuator numbers.
        parameter_signs: ``(P,)`` ``+1`` or ``-1``: the parameter map ``mu -> signs * mu``.
    """

    offset: tuple[int, ...]
    length: tuple[float, ...]
    sensor_source: np.ndarray
    actuator_source: np.ndarray
    parameter_signs: np.ndarray

    def observations(self, obs: np.ndarray) -> np.ndarray:
        """The images of observations ``(n, Ns + P + extra)``: sensors moved, parameters
        mapped, trailing columns (a time feature) unchanged."""
        ns, p = len(self.sensor_source), len(self.parameter_signs)
        out = obs.copy()
        out[:, :ns] = obs[:, self.sensor_source]
        out[:, ns : ns + p] = obs[:, ns : ns + p] * self.parameter_signs.astype(obs.dtype)
        return out

    def actions(self, action: np.ndarray) -> np.ndarray:
        """The images of actions ``(n, Na)``."""
        return action[:, self.actuator_source]

    def describe(self, names: tuple[str, ...]) -> str:
        """E.g. ``shift by 5.5 with mu -> -mu``."""
        shift = ", ".join(f"{v:g}" for v in self.length)
        flipped = [n for n, s in zip(names, self.parameter_signs, strict=True) if s < 0]
        maps = f" with {', '.join(f'{n} -> -{n}' for n in flipped)}" if flipped else ""
        return f"shift by ({shift}){maps}" if len(self.length) > 1 else f"shift by {shift}{maps}"


def _sources(grid, positions: np.ndarray, offset: np.ndarray) -> np.ndarray | None:
    """``source[i]``: the number of the position that the shift moves onto ``positions[i]``
    (``None`` if one of them comes from no position of the set)."""
    moved_from = _shifted(np.arange(grid.n_points), grid, offset)  # rolled[k] = field[k - s]
    number = {int(p): i for i, p in enumerate(positions)}
    source = [number.get(int(moved_from[p])) for p in positions]
    return None if None in source else np.array(source, dtype=np.int64)


def _parameter_maps(pde: ParametricPDE) -> list[np.ndarray]:
    """Sign flips that map the parameter box onto itself, the identity first."""
    low, high = np.asarray(pde.parameters.low), np.asarray(pde.parameters.high)
    flippable = [bool(np.isclose(lo, -hi)) for lo, hi in zip(low, high, strict=True)]
    choices = [(1.0, -1.0) if f else (1.0,) for f in flippable]
    return [np.array(signs) for signs in itertools.product(*choices)]


def _advance(solver, pde: ParametricPDE, y0: np.ndarray, mu: np.ndarray) -> np.ndarray:
    """Rows ``y0`` advanced one control step, uncontrolled, at parameters ``mu`` ``(B, P)``."""
    mu_t = torch.as_tensor(mu)
    Y0 = pde.grid.forward(torch.as_tensor(y0))
    forcing = pde.parametric_forcing(mu_t)
    forcing = torch.zeros_like(Y0) if forcing is None else forcing.expand_as(Y0).clone()
    steps = pde.timeline.steps_per_action
    _, y = solver.advance(Y0, pde.linear_symbol(mu_t), forcing, steps, pde.flux_scale(mu_t))
    return y.numpy()


def layout_symmetries(pde: ParametricPDE) -> list[LayoutSymmetry]:
    """Every shift that maps ``pde``'s control problem onto itself, with its parameter map.

    Candidates are the offsets from actuator 1's centre to every actuator's centre, each with
    every sign flip of the parameters that maps their box onto itself; a candidate is kept when
    it maps the sensors and the actuator shapes onto themselves and the PDE's default solver
    commutes with it for one control step (to ``1e-9`` of the state) from random fields at
    random parameters. The identity comes first.

    Returns:
        The symmetries, the identity first (a layout without others gives ``[identity]``).
    """
    grid = pde.grid
    shapes = np.asarray(pde.actuators, dtype=np.float64)
    centres = np.argmax(shapes, axis=1)
    sensors = np.asarray(pde.sensor_indices, dtype=np.int64)
    rng = np.random.default_rng(0)
    mu = np.stack(
        [rng.uniform(pde.parameters.low, pde.parameters.high) for _ in range(_CHECKS)]
    ).astype(np.float64)
    fields = []
    for _ in range(_CHECKS):  # the PDE's own initial state, made generic (no symmetry of its own)
        y0 = np.asarray(pde.initial_condition(rng), dtype=np.float64)
        scale = max(float(np.abs(y0).max()), 1e-2)
        fields.append(y0 + 0.05 * scale * grid.smooth_field(rng, max_mode=3, std=1.0))
    y0 = np.stack(fields)
    solver = make_solver(pde.default_solver, pde, tuple(pde.solvers))
    after = _advance(solver, pde, y0, mu)
    tolerance = 1e-9 * max(float(np.abs(after).max()), 1.0)
    spacing = np.array(
        [grid.length_x / grid.nx, grid.length_y / grid.ny] if grid.ndim == 2 else [grid.dx]
    )
    found: list[LayoutSymmetry] = []
    offsets = {tuple(int(v) for v in o) for o in grid.cell_offsets(centres[0], centres)}
    for offset in sorted(offsets, key=lambda o: (np.abs(o).sum(), o)):
        move = np.array(offset)
        sensor_source = _sources(grid, sensors, move)
        actuator_source = _sources(grid, centres, move)
        if sensor_source is None or actuator_source is None:
            continue
        moved = np.stack([_shifted(shapes[j], grid, move) for j in actuator_source])
        if not np.allclose(moved, shapes, rtol=0.0, atol=1e-12 * np.abs(shapes).max()):
            continue
        moved_fields = np.stack([_shifted(f, grid, move) for f in y0])
        moved_after = np.stack([_shifted(f, grid, move) for f in after])
        for signs in _parameter_maps(pde):
            image = _advance(solver, pde, moved_fields, mu * signs)
            if np.all(np.isfinite(image)) and np.abs(image - moved_after).max() <= tolerance:
                found.append(
                    LayoutSymmetry(
                        offset,
                        tuple(float(v) for v in move * spacing),
                        sensor_source,
                        actuator_source,
                        signs,
                    )
                )
    return found
