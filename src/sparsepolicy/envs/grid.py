"""Periodic 1-D and 2-D grids, their Fourier transforms, and point sensors / Gaussian actuators.

A grid owns the map between a physical field and its spectrum, so everything above it is
dimension-generic: a field is a flat array of ``n_points`` values (row-major ``(ny, nx)`` in
2-D, ``y`` the slow axis), a spectrum a flat array of ``n_modes`` complex coefficients (the real
FFT's), a diagonal operator a ``(B, n_modes)`` array, a sensor a flat grid index and an
actuator a flat ``(n_points,)`` shape.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

__all__ = [
    "PeriodicGrid",
    "PeriodicGrid2D",
    "collocated_layout",
    "gaussian_actuators",
    "lattice_layout",
]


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

    ndim = 1

    @property
    def shape(self) -> tuple[int, ...]:
        """Points per axis, ``(n_points,)``."""
        return (self.n_points,)

    @property
    def max_wavenumber(self) -> float:
        """Largest wavenumber a flux acts on (below Nyquist), for the solvers' step control."""
        return float(self.wavenumbers[:-1].max())

    def forward(self, y: torch.Tensor) -> torch.Tensor:
        """Spectra ``(..., n_modes)`` of fields ``(..., n_points)`` (real FFT)."""
        return torch.fft.rfft(y)

    def inverse(self, Y: torch.Tensor) -> torch.Tensor:
        """Fields ``(..., n_points)`` of spectra ``(..., n_modes)``."""
        return torch.fft.irfft(Y, n=self.n_points)

    def smooth_field(self, rng: np.random.Generator, max_mode: int, std: float) -> np.ndarray:
        """A smooth random field of mean 0: the Fourier modes ``1 .. max_mode`` of the domain,
        cosine and sine amplitudes ``N(0, std^2)`` drawn from ``rng`` mode by mode."""
        field = np.zeros(self.n_points)
        for n in range(1, max_mode + 1):
            a, b = rng.normal(0.0, std, size=2)
            phase = 2.0 * np.pi * n * self.x / self.length
            field += a * np.cos(phase) + b * np.sin(phase)
        return field

    def cell_offsets(self, index_a: np.ndarray, index_b: np.ndarray) -> np.ndarray:
        """Signed periodic offsets ``b - a`` of flat grid indices in grid cells, in
        ``[-n/2, n/2)``, with a trailing axis of length ``ndim``."""
        d = np.asarray(index_b, dtype=np.int64) - np.asarray(index_a, dtype=np.int64)
        return ((d + self.n_points // 2) % self.n_points - self.n_points // 2)[..., None]

    def periodic_distance(self, index_a: np.ndarray, index_b: np.ndarray) -> np.ndarray:
        """Shortest distance between grid indices on the ring, in grid spacings."""
        return np.abs(self.cell_offsets(index_a, index_b)[..., 0]).astype(np.float64)


@dataclass(frozen=True)
class PeriodicGrid2D:
    """Uniform grid on the periodic rectangle ``[0, length_x) x [0, length_y)``.

    Point ``(j, i)`` (row ``j`` along ``y``, column ``i`` along ``x``) is the flat index
    ``j * nx + i``, at ``(x, y) = (i * dx, j * dy)``. Spectra are the 2-D real FFT's
    ``(ny, nx // 2 + 1)`` coefficients, flattened the same way.

    Attributes:
        nx, ny: Points along ``x`` and ``y`` (even, >= 4).
        length_x, length_y: Side lengths, in length units.
    """

    nx: int
    ny: int
    length_x: float
    length_y: float

    ndim = 2

    def __post_init__(self) -> None:
        for name in ("nx", "ny"):
            n = getattr(self, name)
            if int(n) != n or n < 4 or n % 2:
                raise ValueError(f"{name} must be an even integer >= 4; got {n}")
        for name in ("length_x", "length_y"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0; got {getattr(self, name)}")

    @property
    def shape(self) -> tuple[int, int]:
        """Points per axis as an image, ``(ny, nx)``."""
        return (self.ny, self.nx)

    @property
    def n_points(self) -> int:
        """Number of grid points ``ny * nx`` (the length of a flat field)."""
        return self.ny * self.nx

    @property
    def n_modes(self) -> int:
        """Number of real-FFT coefficients ``ny * (nx // 2 + 1)`` (a flat spectrum's length)."""
        return self.ny * (self.nx // 2 + 1)

    @property
    def coordinates(self) -> tuple[np.ndarray, np.ndarray]:
        """``(x, y)`` of every grid point, two flat ``(n_points,)`` arrays, in length units."""
        y, x = np.meshgrid(
            np.arange(self.ny) * (self.length_y / self.ny),
            np.arange(self.nx) * (self.length_x / self.nx),
            indexing="ij",
        )
        return x.ravel(), y.ravel()

    @property
    def wavevectors(self) -> tuple[np.ndarray, np.ndarray]:
        """Angular wavenumbers ``(kx, ky)`` of the spectral coefficients, two flat
        ``(n_modes,)`` arrays; the Nyquist wavenumbers are set to 0 (an odd derivative cannot
        act on a real signal's Nyquist mode), so ``i kx`` and ``i ky`` are exact derivatives."""
        kx = 2.0 * np.pi * np.arange(self.nx // 2 + 1) / self.length_x
        ky = 2.0 * np.pi * np.fft.fftfreq(self.ny, d=1.0 / self.ny) / self.length_y
        kx[-1] = 0.0
        ky[self.ny // 2] = 0.0
        KY, KX = np.meshgrid(ky, kx, indexing="ij")
        return KX.ravel(), KY.ravel()

    @property
    def laplacian(self) -> np.ndarray:
        """Symbol ``-|k|^2`` of the Laplacian (true Nyquist wavenumbers), ``(n_modes,)``."""
        kx = 2.0 * np.pi * np.arange(self.nx // 2 + 1) / self.length_x
        ky = 2.0 * np.pi * np.fft.fftfreq(self.ny, d=1.0 / self.ny) / self.length_y
        return -(ky[:, None] ** 2 + kx[None, :] ** 2).ravel()

    @property
    def dealias(self) -> np.ndarray:
        """The 2/3-rule mask, 1 on the modes a quadratic nonlinearity resolves, ``(n_modes,)``."""
        mx = np.arange(self.nx // 2 + 1)
        my = np.abs(np.fft.fftfreq(self.ny, d=1.0 / self.ny))
        keep = (my[:, None] < self.ny / 3) & (mx[None, :] < self.nx / 3)
        return keep.astype(np.float64).ravel()

    @property
    def max_wavenumber(self) -> float:
        """Largest ``|k|`` below Nyquist, for the solvers' step control."""
        kx, ky = self.wavevectors
        return float(np.sqrt(kx**2 + ky**2).max())

    def forward(self, y: torch.Tensor) -> torch.Tensor:
        """Flat spectra ``(..., n_modes)`` of flat fields ``(..., n_points)``.

        One axis at a time: torch's batched ``rfft2`` (MKL) rounds a row differently in
        batches of different sizes, its 1-D transforms do not, so a row's result does not
        depend on its batch (tested bitwise), at the cost of about 20%.
        """
        lead = y.shape[:-1]
        rows = torch.fft.rfft(y.reshape(*lead, self.ny, self.nx), dim=-1)
        return torch.fft.fft(rows, dim=-2).reshape(*lead, self.n_modes)

    def inverse(self, Y: torch.Tensor) -> torch.Tensor:
        """Flat fields ``(..., n_points)`` of flat spectra ``(..., n_modes)`` (one axis at a
        time, as :meth:`forward`)."""
        lead = Y.shape[:-1]
        columns = torch.fft.ifft(Y.reshape(*lead, self.ny, self.nx // 2 + 1), dim=-2)
        return torch.fft.irfft(columns, n=self.nx, dim=-1).reshape(*lead, self.n_points)

    def smooth_field(self, rng: np.random.Generator, max_mode: int, std: float) -> np.ndarray:
        """A smooth random flat field of mean 0: the Fourier modes ``(m, n)`` of the domain with
        ``|m|, n <= max_mode`` (each real mode once), cosine and sine amplitudes ``N(0,
        std^2)`` drawn from ``rng`` mode by mode."""
        x, y = self.coordinates
        k, aspect = 2.0 * np.pi / self.length_x, self.length_x / self.length_y
        field = np.zeros(self.n_points)
        for m in range(-max_mode, max_mode + 1):
            for n in range(max_mode + 1):
                if n == 0 and m <= 0:
                    continue  # each real mode once; no mean
                a, b = rng.normal(0.0, std, size=2)
                phase = k * (m * x + n * y * aspect)
                field += a * np.cos(phase) + b * np.sin(phase)
        return field

    def cell_offsets(self, index_a: np.ndarray, index_b: np.ndarray) -> np.ndarray:
        """Signed periodic offsets ``b - a`` of flat grid indices, ``(..., 2)`` as ``(dx, dy)``
        in grid cells, each in ``[-n/2, n/2)``."""
        a, b = np.asarray(index_a, dtype=np.int64), np.asarray(index_b, dtype=np.int64)
        dy = (b // self.nx - a // self.nx + self.ny // 2) % self.ny - self.ny // 2
        dx = (b % self.nx - a % self.nx + self.nx // 2) % self.nx - self.nx // 2
        return np.stack(np.broadcast_arrays(dx, dy), axis=-1)

    def periodic_distance(self, index_a: np.ndarray, index_b: np.ndarray) -> np.ndarray:
        """Shortest distance between flat grid indices on the torus, in grid spacings (cells
        of the two axes counted alike)."""
        return np.sqrt(np.sum(self.cell_offsets(index_a, index_b) ** 2.0, axis=-1))


def gaussian_actuators(
    grid: PeriodicGrid | PeriodicGrid2D, centres: Sequence[int], sigma_cells: float
) -> np.ndarray:
    """Unit-peak Gaussian actuator shapes ``psi_i(x) = exp(-(d(x, c_i) / sigma)^2 / 2)``.

    Args:
        grid: The periodic grid (1-D or 2-D).
        centres: Flat grid indices of the actuator centres, length ``Na``.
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


def lattice_layout(
    grid: PeriodicGrid2D, per_side: int, sigma_cells: float, mean_zero: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """A ``per_side x per_side`` lattice of point sensors and Gaussian jets at the same places:
    the centres of equal cells (4 x 4 on 64 x 64 points: rows and columns ``8 + 16 j``).

    Args:
        grid: The 2-D grid.
        per_side: Actuators along each axis.
        sigma_cells: Jet width in grid spacings.
        mean_zero: Subtract each jet's mean, for a PDE that conserves the mean of its state
            (the actuation then injects none).

    Returns:
        Flat sensor indices ``(Na,)``, row-major over the lattice (``Na = per_side^2``), and
        actuator shapes ``(Na, n_points)``.

    Raises:
        ValueError: ``nx`` or ``ny`` is not a multiple of ``2 * per_side``.
    """
    if int(per_side) != per_side or per_side < 1:
        raise ValueError(f"per_side must be an integer >= 1; got {per_side}")
    per_side = int(per_side)
    sx, rx = divmod(grid.nx, per_side)
    sy, ry = divmod(grid.ny, per_side)
    if rx or ry or sx % 2 or sy % 2:
        raise ValueError(
            f"the grid's nx={grid.nx} and ny={grid.ny} must be multiples of 2 * per_side = "
            f"{2 * per_side}"
        )
    rows = sy // 2 + sy * np.arange(per_side)
    cols = sx // 2 + sx * np.arange(per_side)
    centres = (rows[:, None] * grid.nx + cols[None, :]).ravel()
    shapes = gaussian_actuators(grid, centres, sigma_cells)
    if mean_zero:
        shapes = shapes - shapes.mean(axis=1, keepdims=True)
    return centres, shapes
