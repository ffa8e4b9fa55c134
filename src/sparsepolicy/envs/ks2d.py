"""Parametric 2-D Kuramoto-Sivashinsky equation on a square periodic domain.

y_t + lap(y) + lap^2(y) + |grad y|^2 / 2 + mu f(x, y) = u(x, y, t),
f = cos(4 pi x / L) + cos(4 pi y / L),   (x, y) in [0, L)^2, periodic,

the 1-D paper's forcing (the domain's second mode) along both axes.

Only derivatives of ``y`` enter the dynamics, so the state is taken modulo a constant: the
mean of ``|grad y|^2 / 2``, which would only lower ``y`` uniformly without end, is left out,
the forcing has zero mean and the jets inject none (mean-zero shapes), so ``mean(y)`` keeps its
initial value 0 and ``c1 = mean(y^2)`` measures the fluctuation (the physics test checks that
the full equation's mean obeys ``d mean(y) / dt = -mean(|grad y|^2) / 2`` and its fluctuation is
this state). The default is the 1-D paper's domain along both axes, ``L = 22``, on 32 x 32
points (``dx = 0.69``: the 32 modes that resolve 1-D KS on ``L = 22``; 64 x 64 gives the same
Lyapunov exponent to 15%) with 4 x 4 jets (8 x 8 has the 1-D paper's spacing, 2.75). The
uncontrolled flow is chaotic at every ``mu``: leading Lyapunov exponent 0.14 to 0.18 per time
unit (``benchmarks/lyapunov.py``; on ``L = 11`` the forced flow settles, with exponents below 0
at ``mu = +-0.2``). The forcing keeps the square's symmetries about the origin, the quarter
turns and the reflections, which map the lattice onto itself; a diagonal shift by half the
domain with ``mu -> -mu``; at ``mu = 0`` every lattice shift (tested).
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
        length: Side ``L`` of the square.
        n_points: Points per side (even; a multiple of ``2 * per_side``).
        per_side: Jets per side (4: 4 x 4; 8: 8 x 8).
    """

    name = "ks2d"
    presets: ClassVar[dict[str, dict[str, Any]]] = {"smoke": {"max_episode_steps": 10}}
    # a shared law sees its own sensor and the 4 lattice neighbours (9 adds the diagonals);
    # reproduce prunes it to 15 terms
    auto: ClassVar[dict[str, Any]] = {"local_window": 5, "reproduce_prune_terms": 15}

    def __init__(
        self,
        initial_condition: str = "fixed",
        length: float = 22.0,
        n_points: int = 32,
        per_side: int = 4,
    ):
        if initial_condition not in ("fixed", "random"):
            raise ValueError(
                f"initial_condition must be 'fixed' or 'random'; got {initial_condition!r}"
            )
        self.initial_condition_kind = initial_condition
        self.grid = PeriodicGrid2D(nx=n_points, ny=n_points, length_x=length, length_y=length)
        if (length, n_points, per_side) != (22.0, 32, 4):
            self.name = f"ks2d-L{length:g}-n{n_points}-a{per_side}"
        self.parameters = KS_PARAMETERS
        self.timeline = Timeline(dt=0.1, warmup_steps=1000, steps_per_action=2, n_control_steps=250)
        # Wide jets (half the spacing) at twice 1-D KS's amplitude: of the widths 0.2, 0.35,
        # 0.5 of the spacing and peaks 1, 2, 4, the pair with which a proportional feedback
        # a = -g m0 removes the most c1 (35 to 45%, g = 0.3; docs/environments.md).
        self.sensor_indices, self.actuators = lattice_layout(
            self.grid, per_side, sigma_cells=0.5 * n_points / per_side, mean_zero=True
        )
        self.action_scale = 2.0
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
        self._phase = 4.0 * np.pi / length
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
        where = tuple(f"4 pi {c}_i / {self.grid.length_x:g}" for c in "xy")
        return phase_parameters(np.ones(1), phases, "f", where)

    def initial_condition(self, rng: np.random.Generator) -> np.ndarray:
        if self.initial_condition_kind == "fixed":
            rng = np.random.default_rng(2024)
        return self.grid.smooth_field(rng, max_mode=2, std=0.1)
