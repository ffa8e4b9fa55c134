"""Parameter spaces of parametric PDEs: training grid, full range, evaluation sets.

A :class:`ParameterSpace` is the single description of what ``mu`` may be for one PDE. The
environments draw training parameters from it, validate user-supplied parameters against it and
scale it into the observation; the evaluation protocol (docs/contract.md) draws its interpolation
and extrapolation sets from it with fixed seeds.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

__all__ = ["ParameterSpace"]


@dataclass(frozen=True)
class ParameterSpace:
    """The admissible values of a PDE parameter vector ``mu`` of dimension ``P``.

    Args:
        names: Physical names of the parameters, e.g. ``("mu",)`` or ``("nu", "c", "r")``.
        low: Lower ends of the full (admissible) range, one per parameter.
        high: Upper ends of the full range.
        grid: Training grid: for each parameter the finite set of values drawn during training
            (each parameter independently and uniformly at every reset).
        obs_scale: The observation carries ``mu / obs_scale`` so that it is O(1).
        test_points: Named parameter vectors (e.g. ``"interpolation"``, ``"extrapolation"``).
    """

    names: tuple[str, ...]
    low: tuple[float, ...]
    high: tuple[float, ...]
    grid: tuple[tuple[float, ...], ...]
    obs_scale: tuple[float, ...]
    test_points: Mapping[str, tuple[float, ...]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        p = len(self.names)
        for attr in ("low", "high", "grid", "obs_scale"):
            if len(getattr(self, attr)) != p:
                raise ValueError(f"ParameterSpace.{attr} must have one entry per name ({p})")
        for name, lo, hi, values in zip(self.names, self.low, self.high, self.grid, strict=True):
            if not lo < hi:
                raise ValueError(f"ParameterSpace: range of {name!r} is empty ([{lo}, {hi}])")
            if not values or not all(lo <= v <= hi for v in values):
                raise ValueError(f"ParameterSpace: training grid of {name!r} must lie in range")
        for label, point in self.test_points.items():
            self.validate(point, argument=f"test point {label!r}")

    @property
    def dim(self) -> int:
        """Number of parameters ``P``."""
        return len(self.names)

    @property
    def train_low(self) -> np.ndarray:
        """Lower corner of the training box (smallest grid value per parameter), shape ``(P,)``."""
        return np.array([min(v) for v in self.grid])

    @property
    def train_high(self) -> np.ndarray:
        """Upper corner of the training box (largest grid value per parameter), shape ``(P,)``."""
        return np.array([max(v) for v in self.grid])

    def _range_text(self) -> str:
        return ", ".join(
            f"{n} in [{lo:g}, {hi:g}]"
            for n, lo, hi in zip(self.names, self.low, self.high, strict=True)
        )

    def validate(
        self, mu: float | Sequence[float] | np.ndarray, argument: str = "mu"
    ) -> np.ndarray:
        """Check a parameter vector and return it as a float64 array of shape ``(P,)``.

        Raises:
            ValueError: if ``mu`` has the wrong length, is not finite or lies outside the range.
        """
        try:
            arr = np.asarray(mu, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError) as err:
            raise ValueError(
                f"{argument} must be numeric ({self._range_text()}); got {mu!r}"
            ) from err
        if arr.shape != (self.dim,):
            raise ValueError(
                f"{argument} must have {self.dim} value(s) ({', '.join(self.names)}); "
                f"got shape {np.shape(mu)}"
            )
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{argument} must be finite; got {arr.tolist()}")
        low, high = np.array(self.low), np.array(self.high)
        bad = (arr < low) | (arr > high)
        if np.any(bad):
            which = ", ".join(f"{self.names[i]}={arr[i]:g}" for i in np.flatnonzero(bad))
            raise ValueError(
                f"{argument} outside the admissible range ({self._range_text()}): {which}"
            )
        return arr

    @property
    def physical_scales(self) -> dict[str, float]:
        """``{name: 1 / obs_scale}``: the factor from an observed parameter to the physical one
        (what a law's ``physical=`` argument takes to be written in ``mu`` instead of
        ``mu / obs_scale``)."""
        return {n: 1.0 / s for n, s in zip(self.names, self.obs_scale, strict=True)}

    def observe(self, mu: np.ndarray) -> np.ndarray:
        """Scale physical parameters to their observed form ``mu / obs_scale`` (any shape)."""
        return np.asarray(mu, dtype=np.float64) / np.array(self.obs_scale)

    def sample_train(self, rng: np.random.Generator) -> np.ndarray:
        """Draw one training parameter: each component uniformly from its grid, shape ``(P,)``."""
        return np.array([values[rng.integers(len(values))] for values in self.grid])

    def grid_points(self) -> np.ndarray:
        """All points of the training grid (the Cartesian product), shape ``(n_points, P)``."""
        return np.array(list(itertools.product(*self.grid)), dtype=np.float64)

    def _on_grid(self, mu: np.ndarray) -> np.ndarray:
        on = np.ones(mu.shape[0], dtype=bool)
        for j, values in enumerate(self.grid):
            on &= np.isin(mu[:, j], np.array(values))
        return on

    def _in_train_box(self, mu: np.ndarray) -> np.ndarray:
        return np.all((mu >= self.train_low) & (mu <= self.train_high), axis=1)

    def _rejection_sample(self, n: int, seed: int, low, high, accept) -> np.ndarray:
        if n < 0:
            raise ValueError(f"n must be >= 0; got {n}")
        rng = np.random.default_rng(seed)
        out = np.empty((0, self.dim))
        while out.shape[0] < n:
            draw = rng.uniform(low, high, size=(max(2 * (n - out.shape[0]), 16), self.dim))
            out = np.concatenate([out, draw[accept(draw)]])
        return out[:n]

    def sample_interpolation(self, n: int, seed: int) -> np.ndarray:
        """Parameters drawn uniformly inside the training box but not on the grid, ``(n, P)``."""
        return self._rejection_sample(
            n, seed, self.train_low, self.train_high, lambda m: ~self._on_grid(m)
        )

    def sample_extrapolation(self, n: int, seed: int) -> np.ndarray:
        """Parameters drawn uniformly in the full range but outside the training box, ``(n, P)``.

        Raises:
            ValueError: if the training box fills the full range (there is nothing outside it).
        """
        if np.all(self.train_low <= np.array(self.low)) and np.all(
            self.train_high >= np.array(self.high)
        ):
            raise ValueError("the training box covers the full range: no extrapolation set")
        return self._rejection_sample(
            n, seed, np.array(self.low), np.array(self.high), lambda m: ~self._in_train_box(m)
        )
