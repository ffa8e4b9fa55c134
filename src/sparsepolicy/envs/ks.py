"""Parametric Kuramoto-Sivashinsky equation (paper eq. 15; docs/environments.md).

y_t + y y_x + y_xx + y_xxxx + mu cos(4 pi x / L) = u(x, t),   x in [0, L), periodic.

The paper's case is ``L = 22`` on 64 points with 8 collocated actuators; larger domains keep
its grid spacing and actuator density (``L = 44``: 128 points, 16 actuators; ``L = 88``: 256,
32; ``L = 176``: 512, 64; ``L = 352``: 1024, 128), registered as ``ks-44``, ``ks-88``,
``ks-176`` and ``ks-352``.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import torch

from sparsepolicy.envs.grid import PeriodicGrid, collocated_layout
from sparsepolicy.envs.parameters import ParameterSpace
from sparsepolicy.envs.pde import ParametricPDE, Timeline
from sparsepolicy.envs.symmetry import LocalParameters, phase_parameters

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
        initial_condition: ``"box"`` (the paper's: ``y0_j = 0.5`` for ``4 <= j <= 44`` of 64, i.e.
            on ``[1.375, 15.47]`` for ``L = 22``, scaled with the domain; deterministic) or
            ``"random"`` (a smooth random state: the first four Fourier modes of the domain
            with independent ``N(0, 0.25^2)`` cosine and sine amplitudes).
        length: Domain length ``L`` (the paper: 22).
        n_points: Grid points (the paper: 64); ``n_points / length`` is the resolution.
        n_actuators: Collocated sensors and Gaussian actuators (the paper: 8), at the middle
            points of equal segments; ``n_points`` must be a multiple of ``2 n_actuators``.
    """

    name = "ks"
    polynomial_flux = (0.0, 0.0, 1.0)  # y^2
    # The smoke preset's episodes are short: 1000 control steps take seconds each.
    presets: ClassVar[dict[str, dict[str, Any]]] = {"smoke": {"max_episode_steps": 25}}
    # Measured (docs/results.md "Time limits", docs/few-term-laws.md): bootstrapping through
    # the time limit keeps the KS critic bounded; the largest contributions keep extrapolation.
    auto: ClassVar[dict[str, Any]] = {
        "time_limit": "bootstrap",
        "prune_selection": "contribution",
        "reproduce_prune_terms": 5,
    }

    def __init__(
        self,
        initial_condition: str = "box",
        length: float = 22.0,
        n_points: int = 64,
        n_actuators: int = 8,
    ):
        if initial_condition not in ("box", "random"):
            raise ValueError(
                f"initial_condition must be 'box' or 'random'; got {initial_condition!r}"
            )
        if int(n_points) != n_points or int(n_actuators) != n_actuators or n_actuators < 1:
            raise ValueError(
                f"n_points and n_actuators must be integers (n_actuators >= 1); got "
                f"{n_points}, {n_actuators}"
            )
        self.initial_condition_kind = initial_condition
        self.grid = PeriodicGrid(n_points=int(n_points), length=float(length))
        if (self.grid.length, self.grid.n_points, n_actuators) != (22.0, 64, 8):
            # the dynamics differ: its own transients in the cache
            self.name = f"ks-L{self.grid.length:g}-n{self.grid.n_points}-a{int(n_actuators)}"
        self.parameters = KS_PARAMETERS
        self.timeline = Timeline(
            dt=0.1, warmup_steps=1000, steps_per_action=2, n_control_steps=1000
        )
        self.sensor_indices, self.actuators = collocated_layout(self.grid, int(n_actuators), 0.8)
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

    def local_parameters(self) -> LocalParameters:
        """The forcing at actuator ``i``, ``mu cos(4 pi x_i / L)`` and ``mu sin(4 pi x_i / L)``:
        a shift by one actuator spacing turns one into the other, so a shared law sees the
        forcing's phase at its actuator as well as its amplitude."""
        x = self.grid.x[np.argmax(self.actuators, axis=1)]
        phase = 4.0 * np.pi * x / self.grid.length
        where = f"4 pi x_i / {self.grid.length:g}"
        return phase_parameters(np.ones(1), phase[:, None], "f", (where,))

    def initial_condition(self, rng: np.random.Generator) -> np.ndarray:
        if self.initial_condition_kind == "box":
            n = self.grid.n_points
            y0 = np.zeros(n)
            y0[n // 16 : (45 * n) // 64] = 0.5  # [4, 45) of 64 points
            return y0
        n = np.arange(1, 5)[:, None]
        phase = 2.0 * np.pi * n * self.grid.x[None, :] / self.grid.length
        a, b = rng.normal(0.0, 0.25, size=(2, 4, 1))
        return np.sum(a * np.cos(phase) + b * np.sin(phase), axis=0)
