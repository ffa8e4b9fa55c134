"""Parametric Allen-Cahn equation: stabilise the unstable mixed state.

y_t = eps^2 y_xx + y - y^3 + u(x, t),   mu = [eps],   x in [0, 2 pi), periodic.

``y = 0`` is unstable to every mode with ``eps k < 1``; left alone the state separates into
domains ``y = +-1`` joined by ``tanh`` interfaces of width ``sqrt(2) eps``, and the free energy
``E = int (eps^2 y_x^2 / 2 + (1 - y^2)^2 / 4) dx`` never increases (the physics tests). The
task is to hold the state at zero.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import torch

from sparsepolicy.envs.grid import PeriodicGrid, collocated_layout
from sparsepolicy.envs.parameters import ParameterSpace
from sparsepolicy.envs.pde import ParametricPDE, Timeline

__all__ = ["ALLEN_CAHN_PARAMETERS", "AllenCahn"]

ALLEN_CAHN_PARAMETERS = ParameterSpace(
    names=("eps",),
    low=(0.2,),
    high=(0.6,),
    grid=((0.3, 0.35, 0.4, 0.45, 0.5),),
    obs_scale=(0.1,),  # the observation carries eps / 0.1
    test_points={"interpolation": (0.42,), "extrapolation": (0.24,)},
)


class AllenCahn(ParametricPDE):
    """Allen-Cahn on 64 points of ``[0, 2 pi)``, 8 collocated sensors and actuators."""

    name = "allen-cahn"
    polynomial_flux = (0.0, 0.0, 0.0, -1.0)  # the reaction -y^3 (y is in the linear part)
    presets: ClassVar[dict[str, dict[str, Any]]] = {"smoke": {"max_episode_steps": 25}}

    def __init__(self) -> None:
        self.grid = PeriodicGrid(n_points=64, length=2.0 * np.pi)
        self.parameters = ALLEN_CAHN_PARAMETERS
        self.timeline = Timeline(dt=0.05, warmup_steps=20, steps_per_action=2, n_control_steps=200)
        # half the spacing: neighbouring actuators overlap, so 8 of them can shape smooth fields
        self.sensor_indices, self.actuators = collocated_layout(self.grid, 8, 4.0)
        self.action_scale = 1.0
        # |y| <= max(1, |y0|) + action_scale uncontrolled-or-driven: far above is a failure.
        self.blowup_bound = 1.0e2
        self._k2 = torch.as_tensor(self.grid.wavenumbers**2)[None, :]

    def linear_symbol(self, mu: torch.Tensor) -> torch.Tensor:
        return 1.0 - mu[:, :1] ** 2 * self._k2

    @property
    def flux_symbol(self) -> np.ndarray:
        return np.ones(self.grid.n_modes, dtype=np.complex128)  # a reaction, not a derivative

    def initial_condition(self, rng: np.random.Generator) -> np.ndarray:
        n = np.arange(1, 5)[:, None]
        a, b = rng.normal(0.0, 0.05, size=(2, 4, 1))
        return np.sum(a * np.cos(n * self.grid.x) + b * np.sin(n * self.grid.x), axis=0)
