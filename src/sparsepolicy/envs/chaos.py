"""Is the uncontrolled flow chaotic? Its leading Lyapunov exponent, by Benettin's method.

A reference trajectory from the env's warmed-up state and a copy perturbed by ``1e-7``
(mean-free) are advanced together and the copy renormalised back to that distance every
``every`` solver steps; the exponent is the mean log growth per time unit after the first
``skip`` renormalisations. Every parameter row runs in one batch.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from sparsepolicy.envs.env import build_control
from sparsepolicy.envs.pde import ParametricPDE

__all__ = ["Chaos", "leading_lyapunov_exponent"]

#: The perturbation's size, relative to nothing: small against an O(1) state.
PERTURBATION = 1e-7


@dataclass(frozen=True)
class Chaos:
    """What :func:`leading_lyapunov_exponent` measured, one entry per parameter row.

    Attributes:
        exponent: Leading Lyapunov exponent, per time unit, ``(B,)``.
        c1_mean: Mean of ``c1 = mean(y^2)`` along the reference trajectory, ``(B,)``.
        c1_std: Its standard deviation along the trajectory, ``(B,)``.
    """

    exponent: np.ndarray
    c1_mean: np.ndarray
    c1_std: np.ndarray


def leading_lyapunov_exponent(
    pde: ParametricPDE,
    mu: Sequence[Sequence[float]],
    renormalisations: int = 40,
    every: int = 20,
    skip: int = 10,
) -> Chaos:
    """The uncontrolled flow's leading Lyapunov exponent at each parameter row of ``mu``.

    Args:
        pde: The PDE.
        mu: ``(B, P)`` physical parameters, one trajectory each (initial condition drawn by
            ``np.random.default_rng(0)``, then the PDE's warm-up).
        renormalisations: How many times the copy is renormalised.
        every: Solver steps between renormalisations.
        skip: Renormalisations left out of the mean (the copy aligning with the leading
            direction).
    """
    mus = [np.asarray(m, dtype=np.float64) for m in mu]
    control = build_control(pde, len(mus), max_episode_steps=1)
    control.reset(np.arange(len(mus)), [np.random.default_rng(0) for _ in mus], mus)
    solver, L = control.solver, control.L
    forcing = torch.as_tensor(control._parametric)
    Y = control.Y
    y = solver.physical(Y)
    noise = torch.as_tensor(np.random.default_rng(1).normal(size=y.shape))
    noise -= noise.mean(dim=1, keepdim=True)
    Yp = pde.grid.forward(y + PERTURBATION * noise / noise.norm(dim=1, keepdim=True))
    logs, c1 = [], []
    for _ in range(renormalisations):
        Y, y = solver.advance(Y, L, forcing, every, control.flux_scale)
        Yp, yp = solver.advance(Yp, L, forcing, every, control.flux_scale)
        distance = (yp - y).norm(dim=1)
        logs.append(torch.log(distance / PERTURBATION).numpy())
        c1.append(y.pow(2).mean(dim=1).numpy())
        Yp = pde.grid.forward(y + PERTURBATION * (yp - y) / distance[:, None])
    exponent = np.mean(logs[skip:], axis=0) / (every * pde.timeline.dt)
    return Chaos(exponent, np.mean(c1, axis=0), np.std(c1, axis=0))
