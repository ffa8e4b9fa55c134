"""Parametric Kuramoto-Sivashinsky equation (paper eq. 15, SPEC section 2).

y_t + y y_x + y_xx + y_xxxx + mu cos(4 pi x / L) = u(x, t),   x in [0, 22), periodic.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import torch

from sparsepolicy.envs.grid import PeriodicGrid, collocated_layout
from sparsepolicy.envs.parameters import ParameterSpace
from sparsepolicy.envs.pde import ParametricPDE, Timeline

__all__ = ["KS_PARAMETERS", "KuramotoSivashinsky"]

KS_PARAMETERS = ParameterSpace(
    names=("mu",),
    low=(-0.25,),
    high=(0.25,),
    grid=((-0.2, -0.15, -0.1, -0.05, 0.0, 0.05, 0.1, 0.15, 0.2),),
    obs_scale=(0.1,),  # the observation carries 10 mu
    test_points={"interpolation": (0.121,), "extrapolation": (0.225,)},
)


class KuramotoSivashinsky(ParametricPDE):
    """The KS control problem: 64 points on ``L = 22``, 8 collocated sensors and actuators.

    Args:
        initial_condition: ``"box"`` (SPEC: ``y0_j = 0.5`` for ``4 <= j <= 44``, deterministic) or
            ``"random"`` (a smooth random state: the first four Fourier modes with independent
            ``N(0, 0.25^2)`` cosine and sine amplitudes, for robustness studies).
    """

    name = "ks"
    polynomial_flux = (0.0, 0.0, 1.0)  # y^2
    # The smoke preset's episodes are short: 1000 control steps take seconds each.
    presets: ClassVar[dict[str, dict[str, Any]]] = {"smoke": {"max_episode_steps": 25}}
    # Measured (README "Time limits", "Few-term laws"): bootstrapping through the time limit
    # keeps the KS critic bounded; the largest contributions keep extrapolation.
    auto: ClassVar[dict[str, Any]] = {
        "time_limit": "bootstrap",
        "prune_selection": "contribution",
        "reproduce_prune_terms": 5,
    }

    def __init__(self, initial_condition: str = "box"):
        if initial_condition not in ("box", "random"):
            raise ValueError(
                f"initial_condition must be 'box' or 'random'; got {initial_condition!r}"
            )
        self.initial_condition_kind = initial_condition
        self.grid = PeriodicGrid(n_points=64, length=22.0)
        self.parameters = KS_PARAMETERS
        self.timeline = Timeline(
            dt=0.1, warmup_steps=1000, steps_per_action=2, n_control_steps=1000
        )
        self.sensor_indices, self.actuators = collocated_layout(self.grid, 8, 0.8)
        self.action_scale = 1.0
        # |mean(y)| <= 0.32 + 0.25 * 200 for any admissible actions; far above that is a failure.
        self.blowup_bound = 1.0e3
        # The authors' scheme sets the Nyquist wavenumber to 0 in both operators (SPEC 2).
        k = self.grid.wavenumbers.copy()
        k[-1] = 0.0
        self._k = k
        self._L = torch.as_tensor(k**2 - k**4)[None, :]
        cos_mode = np.cos(4.0 * np.pi * self.grid.x / self.grid.length)
        self._cos_hat = torch.fft.rfft(torch.as_tensor(cos_mode))[None, :]

    def linear_symbol(self, mu: torch.Tensor) -> torch.Tensor:
        return self._L

    @property
    def flux_symbol(self) -> np.ndarray:
        # y y_x = (1/2) (y^2)_x, so N = -(1/2) i k F[y^2].
        return -0.5j * self._k

    def parametric_forcing(self, mu: torch.Tensor) -> torch.Tensor:
        # The mu term sits on the left-hand side of eq. (15): forcing -mu cos(4 pi x / L).
        return -mu[:, :1] * self._cos_hat

    def initial_condition(self, rng: np.random.Generator) -> np.ndarray:
        if self.initial_condition_kind == "box":
            y0 = np.zeros(self.grid.n_points)
            y0[4:45] = 0.5
            return y0
        n = np.arange(1, 5)[:, None]
        phase = 2.0 * np.pi * n * self.grid.x[None, :] / self.grid.length
        a, b = rng.normal(0.0, 0.25, size=(2, 4, 1))
        return np.sum(a * np.cos(phase) + b * np.sin(phase), axis=0)
