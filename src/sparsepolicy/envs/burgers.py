"""Parametric forced viscous Burgers equation.

y_t + y y_x = nu y_xx + a sin(x) + u(x, t),   mu = [nu, a],   x in [0, 2 pi), periodic.

The steady forcing ``a sin(x)`` drives a standing, steepening front; the task is to hold the
state at zero against it. With ``a = 0`` the uncontrolled equation has the Cole-Hopf exact
solutions ``y = -2 nu phi_x / phi`` of the heat equation ``phi_t = nu phi_xx`` (the physics
test).
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import torch

from sparsepolicy.envs.grid import PeriodicGrid, collocated_layout
from sparsepolicy.envs.parameters import ParameterSpace
from sparsepolicy.envs.pde import ParametricPDE, Timeline

__all__ = ["BURGERS_PARAMETERS", "Burgers"]

BURGERS_PARAMETERS = ParameterSpace(
    names=("nu", "a"),
    low=(0.04, 0.0),
    high=(0.25, 1.0),
    grid=((0.08, 0.12, 0.16, 0.2), (0.2, 0.4, 0.6, 0.8)),
    obs_scale=(0.1, 1.0),  # the observation carries nu / 0.1 and a
    test_points={"interpolation": (0.14, 0.5), "extrapolation": (0.05, 0.95)},
)


class Burgers(ParametricPDE):
    """Forced Burgers on 64 points of ``[0, 2 pi)``, 8 collocated sensors and actuators."""

    name = "burgers"
    polynomial_flux = (0.0, 0.0, 1.0)  # y y_x = (y^2 / 2)_x
    presets: ClassVar[dict[str, dict[str, Any]]] = {"smoke": {"max_episode_steps": 25}}

    def __init__(self) -> None:
        self.grid = PeriodicGrid(n_points=64, length=2.0 * np.pi)
        self.parameters = BURGERS_PARAMETERS
        self.timeline = Timeline(dt=0.05, warmup_steps=100, steps_per_action=2, n_control_steps=200)
        # half the spacing: neighbouring actuators overlap, so 8 of them can shape smooth fields
        self.sensor_indices, self.actuators = collocated_layout(self.grid, 8, 4.0)
        # Half the forcing's largest amplitude: the overlapping actuators sum to about 1.25 x
        # the action, so the training box is controllable and extrapolation (a = 0.95) not
        # quite; at 1.0 a saturated policy blows the under-resolved nu = 0.05 case up.
        self.action_scale = 0.5
        # |y| stays O(1 + a / nu) for any admissible action; far above is a failure.
        self.blowup_bound = 1.0e3
        k = self.grid.wavenumbers
        self._k2 = torch.as_tensor(k**2)[None, :]
        k_odd = k.copy()
        k_odd[-1] = 0.0
        self._k_odd = k_odd
        self._sin_hat = torch.fft.rfft(torch.as_tensor(np.sin(self.grid.x)))[None, :]

    def linear_symbol(self, mu: torch.Tensor) -> torch.Tensor:
        return -mu[:, :1] * self._k2

    @property
    def flux_symbol(self) -> np.ndarray:
        return -0.5j * self._k_odd

    def parametric_forcing(self, mu: torch.Tensor) -> torch.Tensor:
        return mu[:, 1:2] * self._sin_hat

    def initial_condition(self, rng: np.random.Generator) -> np.ndarray:
        n = np.arange(1, 4)[:, None]
        a, b = rng.normal(0.0, 0.3, size=(2, 3, 1))
        return np.sum(a * np.cos(n * self.grid.x) + b * np.sin(n * self.grid.x), axis=0)
