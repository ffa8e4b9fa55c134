"""Parametric 2-D Kuramoto-Sivashinsky equation on a square periodic domain.

y_t + lap(y) + lap^2(y) + |grad y|^2 / 2 + mu f(x, y) = u(x, y, t),
f = cos(4 pi x / 22) + cos(4 pi y / 22),   (x, y) in [0, L)^2, periodic,

the 1-D paper's forcing (wavelength 11) along both axes.

Only derivatives of ``y`` enter the dynamics, so the state is taken modulo a constant: the
mean of ``|grad y|^2 / 2``, which would only lower ``y`` uniformly without end, is left out,
the forcing has zero mean and the jets inject none (mean-zero shapes), so ``mean(y)`` keeps its
initial value 0 and ``c1 = mean(y^2)`` measures the fluctuation (the physics test checks that
the full equation's mean obeys ``d mean(y) / dt = -mean(|grad y|^2) / 2`` and its fluctuation is
this state). The default ``L = 11`` on 32 x 32 points with 4 x 4 jets keeps the 1-D paper's
resolution (``dx = 0.34``) and actuator spacing (2.75) along both axes; the uncontrolled flow
is chaotic there (leading Lyapunov exponent 0.35 at ``mu = 0``, measured by
``benchmarks/lyapunov.py``; docs/environments.md). The forcing keeps the square's symmetries
about the origin, the quarter turns and the reflections, which map the lattice onto itself;
at ``mu = 0`` the lattice shifts are symmetries too (tested).
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import torch

from sparsepolicy.envs.grid import PeriodicGrid2D, lattice_layout
from sparsepolicy.envs.ks import KS_PARAMETERS
from sparsepolicy.envs.pde import ParametricPDE, Timeline
from sparsepolicy.envs.symmetry import LocalParameters, phase_parameters

__all__ = ["KuramotoSivashinsky2D"]


class KuramotoSivashinsky2D(ParametricPDE):
    """2-D KS: ``n_points x n_points`` on ``[0, L)^2``, a lattice of collocated sensors and jets.

    The parameter ``mu`` is KS's (the same range, training grid and test points).

    Args:
        initial_condition: ``"fixed"`` (one smooth field, the same every episode, so the
            warm-up transient is cached per ``mu``) or ``"random"`` (a smooth field drawn from
            the env's generator): the Fourier modes with ``|m|, |n| <= 2`` of the domain, with
            ``N(0, 0.1^2)`` amplitudes, mean zero.
        length: Side ``L`` of the square, a multiple of the forcing's wavelength 11.
        n_points: Points per side (even; a multiple of ``2 * per_side``).
        per_side: Jets per side (4: 4 x 4; 8: 8 x 8).
    """

    name = "ks2d"
    presets: ClassVar[dict[str, dict[str, Any]]] = {"smoke": {"max_episode_steps": 10}}

    def __init__(
        self,
        initial_condition: str = "fixed",
        length: float = 11.0,
        n_points: int = 32,
        per_side: int = 4,
    ):
        if initial_condition not in ("fixed", "random"):
            raise ValueError(
                f"initial_condition must be 'fixed' or 'random'; got {initial_condition!r}"
            )
        if not (length > 0 and float(length / 11.0).is_integer()):
            raise ValueError(
                f"length must be a multiple of 11 (the forcing's wavelength); got {length}"
            )
        self.initial_condition_kind = initial_condition
        self.grid = PeriodicGrid2D(nx=n_points, ny=n_points, length_x=length, length_y=length)
        if (length, n_points, per_side) != (11.0, 32, 4):
            self.name = f"ks2d-L{length:g}-n{n_points}-a{per_side}"
        self.parameters = KS_PARAMETERS
        self.timeline = Timeline(dt=0.1, warmup_steps=1000, steps_per_action=2, n_control_steps=250)
        # a jet's width is a fifth of the lattice spacing, as narrow as the grid resolves at 8 x 8
        self.sensor_indices, self.actuators = lattice_layout(
            self.grid, per_side, sigma_cells=0.2 * n_points / per_side, mean_zero=True
        )
        # Four times 1-D KS's: a proportional feedback a = -m0 then removes 99% of c1
        # (at 1.0 it removes 40%; measured, docs/environments.md), so the lattice can
        # control the flow and the law decides how.
        self.action_scale = 4.0
        # the chaotic state stays O(3); far above that is a failure
        self.blowup_bound = 1.0e3
        kx, ky = self.grid.wavevectors
        self._ikx = torch.as_tensor(1j * kx)[None, :]
        self._iky = torch.as_tensor(1j * ky)[None, :]
        k2 = -self.grid.laplacian
        self._L = torch.as_tensor(k2 - k2**2)[None, :]
        mask = self.grid.dealias.copy()
        mask[0] = 0.0  # the mean of |grad y|^2 / 2 only shifts y: left out (module docstring)
        self._mask = torch.as_tensor(mask)[None, :]
        x, y = self.grid.coordinates
        self._phase = 4.0 * np.pi / 22.0
        profile = np.cos(self._phase * x) + np.cos(self._phase * y)
        self._f_hat = self.grid.forward(torch.as_tensor(profile))[None, :]

    def linear_symbol(self, mu: torch.Tensor) -> torch.Tensor:
        return self._L

    def advection_speed(self, Y: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        # |grad y|^2 / 2 carries a perturbation at the velocity grad y
        yx, yy = self.grid.inverse(self._ikx * Y), self.grid.inverse(self._iky * Y)
        return torch.sqrt(yx * yx + yy * yy).amax(dim=1)

    def nonlinearity(self, Y: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        yx, yy = self.grid.inverse(self._ikx * Y), self.grid.inverse(self._iky * Y)
        return -0.5 * self._mask * self.grid.forward(yx * yx + yy * yy)

    def parametric_forcing(self, mu: torch.Tensor) -> torch.Tensor:
        return -mu[:, :1] * self._f_hat

    def local_parameters(self) -> LocalParameters:
        """The forcing's two profiles at jet ``i``, ``mu cos(4 pi x_i / L)`` and its sine (and
        the same in ``y``), those that vanish at every jet of the lattice dropped."""
        x, y = (c[np.argmax(self.actuators, axis=1)] for c in self.grid.coordinates)
        phases = self._phase * np.stack([x, y], axis=1)
        where = ("4 pi x_i / 22", "4 pi y_i / 22")
        return phase_parameters(np.ones(1), phases, "f", where)

    def initial_condition(self, rng: np.random.Generator) -> np.ndarray:
        if self.initial_condition_kind == "fixed":
            rng = np.random.default_rng(2024)
        x, y = self.grid.coordinates
        k = 2.0 * np.pi / self.grid.length_x
        field = np.zeros(self.grid.n_points)
        for m in range(-2, 3):
            for n in range(0, 3):
                if n == 0 and m <= 0:
                    continue  # each real mode once; no mean
                a, b = rng.normal(0.0, 0.1, size=2)
                phase = k * (m * x + n * y)
                field += a * np.cos(phase) + b * np.sin(phase)
        return field
