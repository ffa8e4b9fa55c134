"""Parametric Korteweg-de Vries equation: take the energy out of a wave train.

y_t + 6 y y_x + delta y_xxx = u(x, t),   mu = [delta],   x in [0, 32), periodic.

Uncontrolled, the mass ``int y dx`` and the energy ``int y^2 dx`` are invariants and a soliton
``(c / 2) sech^2(sqrt(c / delta) (x - c t) / 2)`` travels at speed ``c`` unchanged (the physics
tests). Nothing dissipates, so the zero action keeps the initial energy for ever; the task is
to take it out with the actuators. KdV rather than complex Ginzburg-Landau: the solvers here
advance one real field, and KdV's soliton speed and invariants are exact answers.

The default solver is ETDRK4: the dispersive symbol ``i delta k^3`` is integrated exactly and
RK4's stability region covers the imaginary axis, where CNAB2's Adams-Bashforth part slowly
amplifies undamped waves. The symbol is complex, so there is no fused kernel.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import torch

from sparsepolicy.envs.grid import PeriodicGrid, collocated_layout
from sparsepolicy.envs.parameters import ParameterSpace
from sparsepolicy.envs.pde import ParametricPDE, Timeline

__all__ = ["KDV_PARAMETERS", "KortewegDeVries"]

# Dispersion from 0.8 up: below, the steepest waves a saturated policy drives are not resolved
# on 64 points (check_pde blows up at delta = 0.5).
KDV_PARAMETERS = ParameterSpace(
    names=("delta",),
    low=(0.8,),
    high=(4.0,),
    grid=((1.0, 1.5, 2.0, 2.5, 3.0),),
    obs_scale=(1.0,),
    test_points={"interpolation": (2.2,), "extrapolation": (3.8,)},
)


class KortewegDeVries(ParametricPDE):
    """KdV on 64 points of ``[0, 32)``, 8 collocated sensors and actuators."""

    name = "kdv"
    solvers = ("etdrk4", "cnab2")
    polynomial_flux = (0.0, 0.0, 1.0)  # 6 y y_x = 3 (y^2)_x
    presets: ClassVar[dict[str, dict[str, Any]]] = {"smoke": {"max_episode_steps": 25}}

    def __init__(self) -> None:
        self.grid = PeriodicGrid(n_points=64, length=32.0)
        self.parameters = KDV_PARAMETERS
        self.timeline = Timeline(dt=0.05, warmup_steps=0, steps_per_action=4, n_control_steps=100)
        # half the spacing: neighbouring actuators overlap, so 8 of them can shape smooth fields
        self.sensor_indices, self.actuators = collocated_layout(self.grid, 8, 4.0)
        self.action_scale = 0.25
        self.blowup_bound = 1.0e2
        k = self.grid.wavenumbers.copy()
        k[-1] = 0.0  # odd derivatives cannot act on the real Nyquist mode
        self._k = k
        self._L = torch.as_tensor(1j * k**3)[None, :]

    def linear_symbol(self, mu: torch.Tensor) -> torch.Tensor:
        return mu[:, :1] * self._L  # -delta (i k)^3

    @property
    def flux_symbol(self) -> np.ndarray:
        return -3j * self._k

    def initial_condition(self, rng: np.random.Generator) -> np.ndarray:
        """Two solitons (``delta = 1`` shapes) of random speeds in [0.5, 1.5] at random places."""
        y = np.zeros(self.grid.n_points)
        for c, x0 in zip(rng.uniform(0.5, 1.5, 2), rng.uniform(0.0, 32.0, 2), strict=True):
            d = (self.grid.x - x0 + 16.0) % 32.0 - 16.0
            y += 0.5 * c / np.cosh(0.5 * np.sqrt(c) * d) ** 2
        return y
