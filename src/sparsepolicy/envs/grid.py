"""Periodic 1-D grids, their Fourier wavenumbers, and point sensors / Gaussian actuators on them."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["PeriodicGrid", "collocated_layout", "gaussian_actuators"]


@dataclass(frozen=True)
class PeriodicGrid:
    """Uniform grid ``x_j = j * length / n_points`` on the periodic domain ``[0, length)``.

    Fields are spectral quantities for the real FFT (``n_modes = n_points // 2 + 1`` modes).
    """

    n_points: int
    length: float

    def __post_init__(self) -> None:
        if self.n_points < 4 or self.n_points % 2:
            raise ValueError(f"n_points must be an even integer >= 4; got {self.n_points}")
        if not self.length > 0:
            raise ValueError(f"length must be > 0; got {self.length}")

    @property
    def x(self) -> np.ndarray:
        """Grid points, shape ``(n_points,)``, in length units."""
        return np.arange(self.n_points) * (self.length / self.n_points)

    @property
    def dx(self) -> float:
        """Grid spacing in length units."""
        return self.length / self.n_points

    @property
    def n_modes(self) -> int:
        """Number of real-FFT modes ``n_points // 2 + 1`` (mean mode to Nyquist)."""
        return self.n_points // 2 + 1

    @property
    def wavenumbers(self) -> np.ndarray:
        """Angular wavenumbers ``k_n = 2 pi n / length`` of the real-FFT modes, ``(n_modes,)``.

        The Nyquist entry is the true Nyquist wavenumber; PDEs decide how to treat it (odd
        derivatives cannot act on the real Nyquist mode of a real signal).
        """
        return 2.0 * np.pi * np.arange(self.n_modes) / self.length

    def periodic_distance(self, index_a: np.ndarray, index_b: np.ndarray) -> np.ndarray:
        """Shortest distance between grid indices on the ring, in grid spacings."""
        d = np.abs(np.asarray(index_a, dtype=np.float64) - np.asarray(index_b, dtype=np.float64))
        return np.minimum(d, self.n_points - d)


def gaussian_actuators(
    grid: PeriodicGrid, centres: Sequence[int], sigma_cells: float
) -> np.ndarray:
    """Unit-peak Gaussian actuator shapes ``psi_i(x) = exp(-(d(x, c_i) / sigma)^2 / 2)``.

    Args:
        grid: The periodic grid.
        centres: Grid indices of the actuator centres, length ``Na``.
        sigma_cells: Kernel width in grid spacings.

    Returns:
        Array ``(Na, n_points)``; ``u(x) = a @ shapes`` for amplitudes ``a`` of shape ``(Na,)``.
    """
    if not sigma_cells > 0:
        raise ValueError(f"sigma_cells must be > 0; got {sigma_cells}")
    centres = np.asarray(centres)
    if centres.ndim != 1 or np.any(centres < 0) or np.any(centres >= grid.n_points):
        raise ValueError(f"actuator centres must be grid indices in [0, {grid.n_points})")
    d = grid.periodic_distance(np.arange(grid.n_points)[None, :], centres[:, None])
    return np.exp(-0.5 * (d / sigma_cells) ** 2)


def collocated_layout(
    grid: PeriodicGrid, n_actuators: int, sigma_cells: float
) -> tuple[np.ndarray, np.ndarray]:
    """``n_actuators`` point sensors and Gaussian actuators at the same places: the middle
    points of ``n_actuators`` equal segments (KS: ``4 + 8 i`` on 64 points).

    Returns:
        Sensor indices ``(Na,)`` and actuator shapes ``(Na, n_points)``.

    Raises:
        ValueError: ``n_points`` is not a multiple of ``2 * n_actuators``.
    """
    segment, rest = divmod(grid.n_points, n_actuators)
    if n_actuators < 1 or rest or segment % 2:
        raise ValueError(
            f"n_points={grid.n_points} must be a multiple of 2 * n_actuators={2 * n_actuators}"
        )
    centres = segment // 2 + segment * np.arange(n_actuators)
    return centres, gaussian_actuators(grid, centres, sigma_cells)
