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
``(x, y) -> (-x, -y)``. On 8 x 8 every torque and sensor sits on a zero of the laminar
vorticity's ``cos(n y)`` (on 4 x 4 on its extrema): the lattice neither reads nor pushes that
mode, which viscosity alone rebuilds where the turbulence has worn it down (tested; what that
costs at HydroGym's Reynolds number: docs/environments.md).

HydroGym's Kolmogorov flow is this flow at ``Re = (Re_H / n)^2`` (:func:`reynolds_from_hydrogym`):
its configuration (64 x 64, ``Re_H`` about its default 200, its initial state, its four modal
forces ``sin(k y)`` in place of the torques) is built from the arguments below and registered
as ``kolmogorov-hydrogym`` and ``kolmogorov-hydrogym-modal`` (docs/environments.md).
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import torch

from sparsepolicy.envs.grid import PeriodicGrid2D, lattice_layout
from sparsepolicy.envs.parameters import ParameterSpace
from sparsepolicy.envs.pde import ParametricPDE, Timeline
from sparsepolicy.envs.symmetry import LocalParameters, phase_parameters

__all__ = [
    "HYDROGYM_KOLMOGOROV_PARAMETERS",
    "KOLMOGOROV_PARAMETERS",
    "KolmogorovFlow",
    "reynolds_from_hydrogym",
]

KOLMOGOROV_PARAMETERS = ParameterSpace(
    names=("Re",),
    low=(15.0,),
    high=(100.0,),
    grid=((20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0),),
    obs_scale=(50.0,),  # the observation carries Re / 50
    test_points={"interpolation": (45.0,), "extrapolation": (95.0,)},
)


def reynolds_from_hydrogym(reynolds: float, forcing_wavenumber: int = 4) -> float:
    """Our ``Re`` of HydroGym's (and Chandler & Kerswell's) ``Re = 1 / nu``.

    HydroGym drives ``(sin(n y), 0)`` at unit amplitude with viscosity ``1 / Re_H``: its
    laminar flow has amplitude ``U_0 = Re_H / n^2``. Measured in ``U_0`` (time in ``1 / U_0``)
    the flow is ours with ``Re = U_0 / nu = (Re_H / n)^2``: HydroGym's default 200 is our 2500.
    """
    return (reynolds / forcing_wavenumber) ** 2


#: Kolmogorov flow about HydroGym's default (``Re_H = 200``, our 2500): trained at
#: ``Re_H`` 160, 180, 220, tested at 200 (interpolation) and 240 (extrapolation).
HYDROGYM_KOLMOGOROV_PARAMETERS = ParameterSpace(
    names=("Re",),
    low=(reynolds_from_hydrogym(140.0),),
    high=(reynolds_from_hydrogym(250.0),),
    grid=(tuple(reynolds_from_hydrogym(r) for r in (160.0, 180.0, 220.0)),),
    obs_scale=(2500.0,),
    test_points={
        "interpolation": (reynolds_from_hydrogym(200.0),),
        "extrapolation": (reynolds_from_hydrogym(240.0),),
    },
)


class KolmogorovFlow(ParametricPDE):
    """Kolmogorov flow with ``n = 4`` on ``n_points x n_points`` points of ``[0, 2 pi)^2``.

    Args:
        initial_condition: ``"fixed"`` (one small departure, the same every episode, so the
            warm-up is cached per ``Re``) or ``"random"`` (drawn from the env's generator):
            vorticity modes with ``|m|, |n| <= 3`` and ``N(0, 0.2^2)`` amplitudes, mean zero;
            or ``"hydrogym"``: HydroGym's initial vorticity ``cos y - sin x`` (velocity 1 in
            its units, ``1 / U_0`` in ours, ``U_0 = sqrt(Re) / 4`` at the interpolation
            point) in place of the laminar flow, warmed up for 50 of HydroGym's time units
            (``50 U_0`` of ours, 625 at its default ``Re``): from near the laminar flow the
            flow is still far from its attractor after 2,500 time units, from near rest it
            is on it after 50 of HydroGym's (``benchmarks/kolmogorov_hydrogym.py``).
        n_points: Points per side (even; a multiple of ``2 * per_side``).
        per_side: Torques (and sensors) per side (4: 4 x 4; 8: 8 x 8).
        parameters: The parameter space of ``Re`` (default: ``[15, 100]``, trained on 20 to
            80; :data:`HYDROGYM_KOLMOGOROV_PARAMETERS` is HydroGym's range).
        modal_wavenumbers: Instead of the torques, one streamwise body force ``(sin(k y), 0)``
            per wavenumber ``k`` (HydroGym's action set: 4, 5, 6, 7), whose vorticity source
            is ``-k cos(k y)``; the lattice's sensors stay.
        modal_amplitude: The modal forces' amplitude at action 1, as a fraction of the
            laminar body force ``n^2 / Re`` at ``parameters``' interpolation point (HydroGym
            bounds its actions to 0.5 of its unit forcing).
    """

    name = "kolmogorov"
    forcing_wavenumber = 4
    presets: ClassVar[dict[str, dict[str, Any]]] = {"smoke": {"max_episode_steps": 10}}
    # a shared law sees its own sensor and the 4 lattice neighbours (9 adds the diagonals);
    # reproduce prunes it to 15 terms
    auto: ClassVar[dict[str, Any]] = {"local_window": 5, "reproduce_prune_terms": 15}

    def __init__(
        self,
        initial_condition: str = "fixed",
        n_points: int = 32,
        per_side: int = 4,
        parameters: ParameterSpace = KOLMOGOROV_PARAMETERS,
        modal_wavenumbers: tuple[int, ...] | None = None,
        modal_amplitude: float = 0.5,
    ):
        if initial_condition not in ("fixed", "random", "hydrogym"):
            raise ValueError(
                "initial_condition must be 'fixed', 'random' or 'hydrogym'; got "
                f"{initial_condition!r}"
            )
        if parameters.names != ("Re",):
            raise ValueError(f"parameters must be of ('Re',) alone; got {parameters.names}")
        self.initial_condition_kind = initial_condition
        side = 2.0 * np.pi
        self.grid = PeriodicGrid2D(nx=n_points, ny=n_points, length_x=side, length_y=side)
        if (n_points, per_side) != (32, 4):
            self.name = f"kolmogorov-n{n_points}-a{per_side}"
        self.parameters = parameters
        # the Re at which HydroGym's units and its actions' bound are converted to ours
        reference = parameters.test_points.get("interpolation", parameters.train_high)[0]
        # its laminar amplitude U_0 = Re_H / n^2 = sqrt(Re) / n: its time unit is U_0 of ours
        self._hydrogym_u0 = np.sqrt(reference) / self.forcing_wavenumber
        warmup = 400 if initial_condition != "hydrogym" else round(50 * self._hydrogym_u0 / 0.25)
        self.timeline = Timeline(
            dt=0.25, warmup_steps=warmup, steps_per_action=1, n_control_steps=250
        )
        # Wide torques (half the spacing) with a peak source 4 times the laminar flow's
        # vorticity forcing at Re = 64: of the widths 0.2, 0.35, 0.5 of the spacing and peaks
        # 1 to 8, a pair with which a proportional feedback removes the most c1, though at
        # most a quarter (docs/environments.md): the law has more to find.
        self.sensor_indices, self.actuators = lattice_layout(
            self.grid, per_side, sigma_cells=0.5 * n_points / per_side, mean_zero=True
        )
        self.action_scale = 4.0
        n = self.forcing_wavenumber
        _, y = self.grid.coordinates
        if modal_wavenumbers is not None:
            wavenumbers = [int(k) for k in modal_wavenumbers]
            if not wavenumbers or any(not 1 <= k < n_points // 3 for k in wavenumbers):
                raise ValueError(
                    f"modal_wavenumbers must be integers in [1, {n_points // 3}) (resolved after "
                    f"dealiasing on {n_points} points); got {modal_wavenumbers}"
                )
            if not modal_amplitude > 0:
                raise ValueError(f"modal_amplitude must be > 0; got {modal_amplitude}")
            self.name = f"kolmogorov-n{n_points}-modes{''.join(map(str, wavenumbers))}"
            self.actuators = np.stack([-k * np.cos(k * y) for k in wavenumbers])
            self.action_scale = modal_amplitude * n**2 / reference
        # the departure's vorticity stays O(10) on the range; far above that is a failure
        self.blowup_bound = 1.0e3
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
        self._base_u = torch.as_tensor(np.sin(n * y))[None, :]  # U_L
        self._base_wy = torch.as_tensor(n**2 * np.sin(n * y))[None, :]  # d w_L / dy

    @property
    def solvers(self) -> tuple[str, ...]:
        # CNAB2's Adams-Bashforth advection amplifies the grid-scale modes a little each step,
        # which viscosity damps at the default range's Re <= 100 (on 32 x 32 both solvers give
        # the same energy and dissipation at Re = 95). At HydroGym's Re = 2500 on 64 x 64 it
        # no longer does: CNAB2 puts 80% of the enstrophy in the last resolved shell and
        # dissipates 8 times too much; ETDRK4 0.03%, as CNAB2 at a quarter of its step
        # (benchmarks/kolmogorov_hydrogym.py, docs/environments.md).
        if self.parameters.high[0] > KOLMOGOROV_PARAMETERS.high[0]:
            return ("etdrk4", "cnab2")
        return ("cnab2", "etdrk4")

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
        if self.initial_condition_kind == "hydrogym":
            x, y = self.grid.coordinates
            n = self.forcing_wavenumber
            return (np.cos(y) - np.sin(x)) / self._hydrogym_u0 + n * np.cos(n * y)
        if self.initial_condition_kind == "fixed":
            rng = np.random.default_rng(2024)
        return self.grid.smooth_field(rng, max_mode=3, std=0.2)
