"""Parametric Fisher-KPP equation: stop an invasion by modulating its growth rate.

y_t = D y_xx + r y (1 - y) + u(x, t) y,   mu = [D, r],   x in [0, 16), periodic.

A population ``y`` grows logistically at rate ``r`` and spreads by diffusion ``D``; left alone a
local patch invades the domain behind fronts of speed ``2 sqrt(D r)`` (the physics test), and
the state ``y = 0`` is unstable to every mode with ``D k^2 < r``. The task is to drive the
population to zero. The control is bilinear, a local change ``u`` of the growth rate
(harvesting or a toxin where ``u < 0``): it acts where there is a population, and a positive
population stays positive. (An additive source ``+ u`` is not a model of a population: it
drives ``y`` below zero, where ``r y (1 - y)`` runs to ``-inf`` in finite time, and no agent
learned through those blow-ups.) The rate multiplies the nonlinearity too, ``N = r F[-y^2 +
(u / r) y]``: :meth:`flux_scale` gives the solvers that factor per row.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import torch

from sparsepolicy.envs.grid import PeriodicGrid, collocated_layout
from sparsepolicy.envs.parameters import ParameterSpace
from sparsepolicy.envs.pde import ParametricPDE, Timeline

__all__ = ["FISHER_KPP_PARAMETERS", "FisherKPP"]

FISHER_KPP_PARAMETERS = ParameterSpace(
    names=("D", "r"),
    low=(0.05, 0.2),
    high=(0.5, 1.2),
    grid=((0.1, 0.2, 0.3), (0.3, 0.5, 0.7, 0.9)),
    obs_scale=(0.1, 0.1),  # the observation carries D / 0.1 and r / 0.1
    test_points={"interpolation": (0.25, 0.6), "extrapolation": (0.45, 1.1)},
)


class FisherKPP(ParametricPDE):
    """Fisher-KPP on 64 points of ``[0, 16)``, 8 collocated sensors and actuators."""

    name = "fisher-kpp"
    polynomial_flux = (0.0, 0.0, -1.0)  # the reaction -y^2, times r (flux_scale)
    actuation = "bilinear"
    # fast is the generic gradient law: with its gates settled onto the exported ones over the
    # last round, validation c1 0.0010 against random search's 0.032 (seed 1; before the
    # settling its deterministic gates all closed; docs/algorithms.md "Gates at export")
    presets: ClassVar[dict[str, dict[str, Any]]] = {"smoke": {"max_episode_steps": 25}}

    def __init__(self) -> None:
        self.grid = PeriodicGrid(n_points=64, length=16.0)
        self.parameters = FISHER_KPP_PARAMETERS
        self.timeline = Timeline(dt=0.05, warmup_steps=20, steps_per_action=2, n_control_steps=200)
        # half the spacing: neighbouring actuators overlap, so 8 of them can shape smooth fields
        self.sensor_indices, self.actuators = collocated_layout(self.grid, 8, 4.0)
        # The full harvest, sum_i psi_i >= 1.235 everywhere, just beats the fastest growth of
        # the training box (r = 1.2), so every population can be driven to zero, but a policy
        # that harvests no harder than its r needs (the action cost) must read r: at r = 0.6 a
        # constant -0.5 earns more than -1, at r = 1.1 it lets the population grow back.
        self.action_scale = 1.0
        # 0 <= y <= 1 + max(u) / r: a maximal growth boost saturates below 1 + 1.27 / 0.2 = 7.4
        # (r >= 0.2); a larger state is a solver failure, not a physical one.
        peak = float(np.max(self.actuators.sum(axis=0)))
        self.blowup_bound = 2.0 * (1.0 + self.action_scale * peak / self.parameters.low[1])
        self._k2 = torch.as_tensor(self.grid.wavenumbers**2)[None, :]

    def linear_symbol(self, mu: torch.Tensor) -> torch.Tensor:
        return mu[:, 1:2] - mu[:, :1] * self._k2

    @property
    def flux_symbol(self) -> np.ndarray:
        return np.ones(self.grid.n_modes, dtype=np.complex128)  # a reaction, not a derivative

    def flux_scale(self, mu: torch.Tensor) -> torch.Tensor:
        return mu[:, 1:2]

    def initial_condition(self, rng: np.random.Generator) -> np.ndarray:
        """A patch of height in [0.2, 0.5] and width in [0.5, 1.5] at a random place."""
        height, width, centre = rng.uniform((0.2, 0.5, 0.0), (0.5, 1.5, 16.0))
        d = (self.grid.x - centre + 8.0) % 16.0 - 8.0
        return height * np.exp(-0.5 * (d / width) ** 2)
