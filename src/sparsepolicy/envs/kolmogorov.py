"""Parametric 2-D Kolmogorov flow: incompressible Navier-Stokes in vorticity form.

w_t + U . grad w = lap(w) / Re + F + u(x, y, t),   U = (psi_y, -psi_x),  -lap(psi) = w,
F = -(n^3 / Re) cos(n y),   (x, y) in [0, 2 pi)^2, periodic, n = 4.

The body force ``(n^2 / Re) sin(n y)`` along ``x`` (vorticity source ``F``) holds the laminar
flow ``U_L = (sin(n y), 0)``, ``w_L = -n cos(n y)``, at unit amplitude for every ``Re``, so the
parameter is the Reynolds number alone (Chandler & Kerswell 2013's ``Re_CK`` relates to it by
``Re = Re_CK^2 / n^2``). The state is the departure ``y = w - w_L`` from the laminar flow: it is
0 at the laminar state, ``c1 = mean(y^2)`` is the departure's enstrophy, which on a periodic
domain is ``Re`` times the rate at which the departure's kinetic energy is dissipated, and
the sensors read the departure. The laminar flow is linearly stable below ``Re_c = 6.2``
(from the linearised operator's spectrum; the physics test checks the solver's decay and
growth on both sides). Uncontrolled, the departure settles on travelling waves up to about
``Re = 50`` and is chaotic above about 60 (``benchmarks/lyapunov.py``): the training range
``Re`` in [20, 80] spans both, the extrapolation range reaches 100.

The actuators are a lattice of localised torques: each is the curl of a swirling body force
whose vorticity source is a Gaussian, made mean-zero because the mean vorticity of a periodic
flow is 0. The flow's symmetries that map the 4 x 4 lattice onto itself (tested): the lattice
shifts (one lattice step in ``y`` is a whole forcing period ``2 pi / n``), and the half turn
``(x, y) -> (-x, -y)``.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import torch

from sparsepolicy.envs.grid import PeriodicGrid2D, lattice_layout
from sparsepolicy.envs.parameters import ParameterSpace
from sparsepolicy.envs.pde import ParametricPDE, Timeline
from sparsepolicy.envs.symmetry import LocalParameters, phase_parameters

__all__ = ["KOLMOGOROV_PARAMETERS", "KolmogorovFlow"]

KOLMOGOROV_PARAMETERS = ParameterSpace(
    names=("Re",),
    low=(15.0,),
    high=(100.0,),
    grid=((20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0),),
    obs_scale=(50.0,),  # the observation carries Re / 50
    test_points={"interpolation": (45.0,), "extrapolation": (95.0,)},
)


class KolmogorovFlow(ParametricPDE):
    """Kolmogorov flow with ``n = 4`` on ``n_points x n_points`` points of ``[0, 2 pi)^2``.

    Args:
        initial_condition: ``"fixed"`` (one small departure, the same every episode, so the
            warm-up is cached per ``Re``) or ``"random"`` (drawn from the env's generator):
            vorticity modes with ``|m|, |n| <= 3`` and ``N(0, 0.2^2)`` amplitudes, mean zero.
        n_points: Points per side (even; a multiple of ``2 * per_side``).
        per_side: Torques per side (4: 4 x 4; 8: 8 x 8).
    """

    name = "kolmogorov"
    forcing_wavenumber = 4
    presets: ClassVar[dict[str, dict[str, Any]]] = {"smoke": {"max_episode_steps": 10}}
    # a shared law sees its own sensor and the 4 lattice neighbours (9 adds the diagonals);
    # reproduce prunes it to 15 terms
    auto: ClassVar[dict[str, Any]] = {"local_window": 5, "reproduce_prune_terms": 15}

    def __init__(self, initial_condition: str = "fixed", n_points: int = 32, per_side: int = 4):
        if initial_condition not in ("fixed", "random"):
            raise ValueError(
                f"initial_condition must be 'fixed' or 'random'; got {initial_condition!r}"
            )
        self.initial_condition_kind = initial_condition
        side = 2.0 * np.pi
        self.grid = PeriodicGrid2D(nx=n_points, ny=n_points, length_x=side, length_y=side)
        if (n_points, per_side) != (32, 4):
            self.name = f"kolmogorov-n{n_points}-a{per_side}"
        self.parameters = KOLMOGOROV_PARAMETERS
        self.timeline = Timeline(dt=0.25, warmup_steps=400, steps_per_action=1, n_control_steps=250)
        # Wide torques (half the spacing) with a peak source 4 times the laminar flow's
        # vorticity forcing at Re = 64: of the widths 0.2, 0.35, 0.5 of the spacing and peaks
        # 1 to 8, a pair with which a proportional feedback removes the most c1, though at
        # most a quarter (docs/environments.md): the law has more to find.
        self.sensor_indices, self.actuators = lattice_layout(
            self.grid, per_side, sigma_cells=0.5 * n_points / per_side, mean_zero=True
        )
        self.action_scale = 4.0
        # the departure's vorticity stays O(10) on the range; far above that is a failure
        self.blowup_bound = 1.0e3
        n = self.forcing_wavenumber
        kx, ky = self.grid.wavevectors
        k2 = -self.grid.laplacian
        self._k2 = torch.as_tensor(k2)[None, :]
        self._ikx = torch.as_tensor(1j * kx)[None, :]
        self._iky = torch.as_tensor(1j * ky)[None, :]
        # the streamfunction of a vorticity: psi = w / |k|^2, none for the mean
        inverse = np.where(k2 > 0, 1.0 / np.where(k2 > 0, k2, 1.0), 0.0)
        self._inverse_laplacian = torch.as_tensor(inverse)[None, :]
        mask = self.grid.dealias.copy()
        mask[0] = 0.0  # a periodic flow's mean vorticity is 0
        self._mask = torch.as_tensor(mask)[None, :]
        _, y = self.grid.coordinates
        self._base_u = torch.as_tensor(np.sin(n * y))[None, :]  # U_L
        self._base_wy = torch.as_tensor(n**2 * np.sin(n * y))[None, :]  # d w_L / dy

    def linear_symbol(self, mu: torch.Tensor) -> torch.Tensor:
        return -self._k2 / mu[:, :1]

    def velocity(self, Y: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The departure's velocity ``(u, v)``, each ``(B, n_points)``, of its spectrum."""
        psi = self._inverse_laplacian * Y
        return self.grid.inverse(self._iky * psi), self.grid.inverse(-self._ikx * psi)

    def advection_speed(self, Y: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        u, v = self.velocity(Y)
        return torch.sqrt((self._base_u + u) ** 2 + v**2).amax(dim=1)

    def nonlinearity(self, Y: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        # -(U_L + u) . grad(w_L + y), with U_L . grad w_L = 0: the advection of the departure
        # by the laminar flow, of the laminar vorticity by the departure, and of itself.
        u, v = self.velocity(Y)
        wx, wy = self.grid.inverse(self._ikx * Y), self.grid.inverse(self._iky * Y)
        advection = (self._base_u + u) * wx + v * (self._base_wy + wy)
        return -self._mask * self.grid.forward(advection)

    def local_parameters(self) -> LocalParameters:
        """``Re`` times the laminar vorticity's profile ``cos(n y_i)`` at torque ``i`` (and its
        sine), those that vanish at every torque dropped: on the 4 x 4 lattice every torque sits
        at the same phase, ``Re_c = Re cos(4 y_i) = -Re``."""
        y = self.grid.coordinates[1][np.argmax(self.actuators, axis=1)]
        phases = self.forcing_wavenumber * y[:, None]
        where = (f"{self.forcing_wavenumber} y_i",)
        return phase_parameters(np.ones(1), phases, "Re_", where, parameter="Re")

    def initial_condition(self, rng: np.random.Generator) -> np.ndarray:
        if self.initial_condition_kind == "fixed":
            rng = np.random.default_rng(2024)
        return self.grid.smooth_field(rng, max_mode=3, std=0.2)
