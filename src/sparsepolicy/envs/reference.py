"""A plain, single-environment numpy version of the authors' KS scheme: the test oracle.

Written for clarity, not speed: full complex FFTs, one Python loop over sub-steps, the package's
conventions (grid ``x_j = j L / Nx``, forcing ``-mu cos(4 pi x / L)``, periodic Gaussian
actuators) and float64 throughout. The test suite checks the batched solvers against it, and
``benchmarks/env_throughput.py`` uses it as the baseline.
"""

from __future__ import annotations

import numpy as np

__all__ = ["ReferenceKS"]


class ReferenceKS:
    """The KS control problem (docs/environments.md), one episode, numpy only.

    Args:
        mu: The parameter.
        substeps: CNAB2 sub-steps per solver step (15).
    """

    def __init__(self, mu: float, substeps: int = 15):
        self.n, self.length, self.dt, self.substeps = 64, 22.0, 0.1, substeps
        self.x = np.arange(self.n) * self.length / self.n
        index = np.concatenate([np.arange(self.n // 2), [0], np.arange(-self.n // 2 + 1, 0)])
        k = 2.0 * np.pi * index / self.length  # Nyquist wavenumber set to 0
        self.linear = k**2 - k**4
        self.nonlinear_factor = -0.5j * k
        centres = 4 + 8 * np.arange(8)
        d = np.abs(np.arange(self.n)[None, :] - centres[:, None])
        d = np.minimum(d, self.n - d)
        self.actuators = np.exp(-0.5 * (d / 0.8) ** 2)
        self.sensors = centres
        self.parametric = -mu * np.cos(4.0 * np.pi * self.x / self.length)
        self.mu = mu

    def solver_step(self, y: np.ndarray, forcing: np.ndarray) -> np.ndarray:
        """One solver step ``dt`` of CNAB2 with the physical forcing held; returns the new state."""
        h = self.dt / self.substeps
        forcing_hat = np.fft.fft(forcing)
        Y = np.fft.fft(y)
        N_now = self.nonlinear_factor * np.fft.fft(y * y)
        for _ in range(self.substeps):
            N_prev = N_now
            v = np.fft.ifft(Y)
            N_now = self.nonlinear_factor * np.fft.fft(v * v)
            Y = (
                (1 + 0.5 * h * self.linear) * Y
                + 1.5 * h * N_now
                - 0.5 * h * N_prev
                + h * forcing_hat
            ) / (1 - 0.5 * h * self.linear)
        return np.real(np.fft.ifft(Y))

    def initial_state(self) -> np.ndarray:
        """The state at ``t = 100`` after the uncontrolled transient from the box IC."""
        y = np.zeros(self.n)
        y[4:45] = 0.5
        for _ in range(1000):
            y = self.solver_step(y, self.parametric)
        return y

    def step(self, y: np.ndarray, action: np.ndarray) -> tuple[np.ndarray, float]:
        """One control step (2 solver steps, action held); returns the new state and reward."""
        reward = -(np.mean(y**2) + 0.1 * np.mean(action**2))
        forcing = action @ self.actuators + self.parametric
        for _ in range(2):
            y = self.solver_step(y, forcing)
        return y, reward
