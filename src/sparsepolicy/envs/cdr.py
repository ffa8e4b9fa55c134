"""Parametric convection-diffusion-reaction equation (paper eq. 18; docs/environments.md).

y_t + c y_x - nu y_xx - r y = u(x, t),   mu = [nu, c, r],   x in [0, 1), periodic.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import torch

from sparsepolicy.envs.grid import PeriodicGrid, gaussian_actuators
from sparsepolicy.envs.parameters import ParameterSpace
from sparsepolicy.envs.pde import ParametricPDE, Timeline

__all__ = ["CDR_PARAMETERS", "ConvectionDiffusionReaction"]

CDR_PARAMETERS = ParameterSpace(
    names=("nu", "c", "r"),
    low=(0.001, 0.1, 0.1),
    high=(0.008, 0.35, 0.35),
    grid=(
        (0.001, 0.002, 0.003, 0.004, 0.005, 0.006, 0.007),
        (0.1, 0.125, 0.15, 0.175, 0.2),
        (0.1, 0.125, 0.15, 0.175, 0.2),
    ),
    obs_scale=(0.01, 0.1, 0.1),  # the observation carries nu / 0.01, c / 0.1, r / 0.1
    test_points={
        "interpolation": (0.006, 0.191, 0.179),
        "extrapolation": (0.008, 0.313, 0.303),
    },
)


class ConvectionDiffusionReaction(ParametricPDE):
    """The CDR control problem: 200 points on ``[0, 1)``, 8 sensors, 8 Gaussian actuators.

    The free dynamics are propagated exactly in Fourier space and the actuation profile is added
    as an increment per solver step (controlgym's model).
    """

    name = "cdr"
    forcing_is_increment = True
    # 50-step episodes: more of them, in larger rounds (docs/results.md "Time limits"). The
    # quickest good law is random search pruned to 10 terms (docs/algorithms.md).
    presets: ClassVar[dict[str, dict[str, Any]]] = {
        "default": {
            "episodes": 800,
            "warmup_episodes": 80,
            "num_envs": 16,
            "eval_every": 80,
            "checkpoint_every": 160,
        },
        "fast": {"agent": "l1-local-ars", "prune": {"terms": 10, "at_episode": 4320}},
    }
    # Measured (docs/results.md "Time limits", docs/few-term-laws.md): the bootstrap diverges
    # the CDR critic; the greedy refit keeps both sets at 10 terms per actuator.
    auto: ClassVar[dict[str, Any]] = {
        "time_limit": "time-to-go",
        "prune_selection": "greedy",
        "reproduce_prune_terms": 10,
        # the sensors sit between the actuators: two on each side
        "local_window": 4,
    }

    def __init__(self) -> None:
        self.grid = PeriodicGrid(n_points=200, length=1.0)
        self.parameters = CDR_PARAMETERS
        self.timeline = Timeline(dt=0.1, warmup_steps=50, steps_per_action=2, n_control_steps=50)
        centres = np.array([int((i + 0.5) * 25) for i in range(8)])
        self.actuators = gaussian_actuators(self.grid, centres, sigma_cells=2.5)
        self.sensor_indices = 25 * np.arange(8)
        self.action_scale = 0.25
        # Uncontrolled growth is at most exp(0.35 * 15) ~ 190 on an O(1) initial state.
        self.blowup_bound = 1.0e4
        k = self.grid.wavenumbers
        k_odd = k.copy()
        k_odd[-1] = 0.0  # advection cannot act on the real Nyquist mode; diffusion does
        self._k_odd = torch.as_tensor(k_odd)[None, :]
        self._k2 = torch.as_tensor(k**2)[None, :]

    def linear_symbol(self, mu: torch.Tensor) -> torch.Tensor:
        nu, c, r = mu[:, 0:1], mu[:, 1:2], mu[:, 2:3]
        return -1j * c * self._k_odd - nu * self._k2 + r

    def initial_condition(self, rng: np.random.Generator) -> np.ndarray:
        amplitude = rng.uniform(0.9, 1.1)
        width = rng.uniform(0.04, 0.06)
        return amplitude / np.cosh((self.grid.x - 0.5) / width)
