"""Dictionaries of candidate functions ``Theta(s)`` (paper sections 3.3 and 4.2).

A library maps observations ``(..., n_inputs)`` to features ``(..., n_features)`` in torch, and
describes the same features symbolically (sympy) so that a learned coefficient matrix can be read
as a closed-form law. For every library one integer matrix is the single source of truth from
which the forward pass, the sympy features and the feature names are all derived.
"""

from __future__ import annotations

import itertools
import keyword
import math
from collections.abc import Mapping, Sequence
from typing import Any, ClassVar

import numpy as np
import sympy
import torch
from torch import nn

from sparsepolicy.policies._validation import check_int
from sparsepolicy.policies.equations import term_text

__all__ = [
    "LIBRARIES",
    "ConcatLibrary",
    "FourierLibrary",
    "Library",
    "PolynomialLibrary",
    "library_from_config",
    "observation_library",
]

#: Most features a library may have (a bound checked before building: 100,000 monomials of a
#: batch of 256 are 100 MB of fp32 features).
MAX_FEATURES = 100_000


def _check_input_names(input_names: Sequence[str] | None, n_inputs: int) -> tuple[str, ...]:
    if input_names is None:
        # 1-based like the paper's m1..m8 and a1..a8.
        return tuple(f"x{i + 1}" for i in range(n_inputs))
    if isinstance(input_names, str):
        raise ValueError(
            f"input_names must be a sequence of strings, got the string {input_names!r}"
        )
    names = tuple(input_names)
    if len(names) != n_inputs:
        raise ValueError(f"input_names must have n_inputs={n_inputs} entries, got {len(names)}")
    for name in names:
        # Names become sympy symbols and lambdify arguments, and are joined by spaces in text.
        if not isinstance(name, str) or not name.isidentifier() or keyword.iskeyword(name):
            raise ValueError(f"input_names entries must be Python identifiers, got {name!r}")
    if len(set(names)) != len(names):
        raise ValueError(f"input_names must be unique, got {list(names)}")
    return names


class Library(nn.Module):
    """Base class: a fixed feature map ``Theta: (..., n_inputs) -> (..., n_features)``, no weights.

    Subclasses set ``kind`` (their key in ``LIBRARIES``), implement ``forward``, ``symbolic`` and
    ``_kwargs`` (their constructor arguments), and call ``_check_input`` on the forward input.

    Attributes:
        n_inputs: Number of input variables.
        input_names: One identifier per input column, used for symbols and feature names.
    """

    kind: ClassVar[str]

    def __init__(self, n_inputs: int, input_names: Sequence[str] | None = None) -> None:
        super().__init__()
        self.n_inputs = check_int("n_inputs", n_inputs, 1)
        self.input_names = _check_input_names(input_names, self.n_inputs)

    @property
    def n_features(self) -> int:
        """Number of output features (columns of ``Theta``)."""
        raise NotImplementedError

    def symbols(self) -> tuple[sympy.Symbol, ...]:
        """The sympy symbols of the inputs, in column order."""
        return tuple(sympy.Symbol(name) for name in self.input_names)

    def symbolic(self, variables: Sequence[sympy.Expr] | None = None) -> list[sympy.Expr]:
        """The features as sympy expressions of ``variables`` (default: ``symbols()``).

        Args:
            variables: One sympy expression per input, e.g. ``10 * mu`` to express a feature in a
                physical parameter when the observation carries ``10 * mu``.

        Returns:
            ``n_features`` expressions, in column order.
        """
        raise NotImplementedError

    def combine(self, x: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
        """``Theta(x) @ weight``: the linear model of these features with coefficients
        ``weight``, which a library may compute without forming ``Theta`` (see
        :meth:`PolynomialLibrary.combine`).

        Args:
            x: ``(..., n_inputs)`` floating-point tensor.
            weight: ``(n_features, n_outputs)`` coefficients, of ``x``'s dtype and device.

        Returns:
            ``(..., n_outputs)``.
        """
        return self(x) @ weight

    def feature_names(self) -> list[str]:
        """pysindy-style names, one per column: ``1``, ``m1``, ``m1^2``, ``m1 m3``, ``sin(2 x)``."""
        symbols = self.symbols()
        return [term_text(feature, symbols) for feature in self.symbolic()]

    def config(self) -> dict[str, Any]:
        """JSON-serialisable constructor arguments; ``library_from_config`` rebuilds the library."""
        return {"type": self.kind, **self._kwargs()}

    def _kwargs(self) -> dict[str, Any]:
        raise NotImplementedError

    def _check_input(self, x: torch.Tensor) -> None:
        if not isinstance(x, torch.Tensor) or not torch.is_floating_point(x):
            raise ValueError("input must be a floating-point torch.Tensor")
        if x.ndim < 1 or x.shape[-1] != self.n_inputs:
            raise ValueError(
                f"input must have shape (..., n_inputs={self.n_inputs}), got {tuple(x.shape)}"
            )

    def __add__(self, other: Library) -> ConcatLibrary:
        return ConcatLibrary([self, other])

    def extra_repr(self) -> str:
        return f"n_inputs={self.n_inputs}, n_features={self.n_features}"


class PolynomialLibrary(Library):
    """All monomials of total degree ``<= degree`` in the inputs, cross products included.

    Column order is pysindy's: by total degree, then lexicographic in the inputs
    (``1, x1, x2, x1^2, x1 x2, x2^2, ...``); there are ``C(n_inputs + degree, degree)`` columns
    with the constant (220 for 9 inputs at degree 3, 364 for 11).

    ``parameter_inputs`` with ``parameter_degree`` caps the total degree of some inputs (a PDE's
    parameters) in every monomial: degree 1 keeps a law affine in the parameter, the form that
    extends beyond the parameters it was trained on (``mu m1^2`` stays, ``mu^3`` and
    ``mu^2 m1`` go).

    The forward pass is pure torch: each monomial is a product of ``degree`` columns of
    ``[1, x]`` picked by an index matrix derived once from ``powers``, so it runs on any device
    and dtype, supports autograd, and has no Python loop over features. :meth:`combine`, the
    law ``Theta(x) @ weight``, contracts the coefficients as a tensor with ``[1, x]`` instead,
    where that is cheaper.

    Args:
        n_inputs: Number of input variables, >= 1.
        degree: Maximum total degree, >= 0.
        input_names: Identifiers of the inputs (default ``x1..xn``).
        include_bias: Whether to include the constant feature ``1``.
        parameter_inputs: Input columns whose joint degree ``parameter_degree`` caps.
        parameter_degree: Highest total degree of ``parameter_inputs`` in a monomial
            (``None``: ``degree``, no cap).

    Attributes:
        powers: Integer tensor ``(n_features, n_inputs)``; ``powers[f, i]`` is the exponent of
            input ``i`` in feature ``f``.
    """

    kind = "polynomial"

    def __init__(
        self,
        n_inputs: int,
        degree: int = 3,
        input_names: Sequence[str] | None = None,
        include_bias: bool = True,
        parameter_inputs: Sequence[int] = (),
        parameter_degree: int | None = None,
    ) -> None:
        super().__init__(n_inputs, input_names)
        self.degree = check_int("degree", degree, 0)
        self.include_bias = bool(include_bias)
        if not self.include_bias and self.degree == 0:
            raise ValueError("degree must be >= 1 when include_bias=False (no features left)")
        self.parameter_inputs = tuple(
            check_int("parameter_inputs entry", i, 0, self.n_inputs - 1) for i in parameter_inputs
        )
        if len(set(self.parameter_inputs)) != len(self.parameter_inputs):
            raise ValueError(f"parameter_inputs must be distinct, got {list(parameter_inputs)}")
        self.parameter_degree = (
            None if parameter_degree is None else check_int("parameter_degree", parameter_degree, 0)
        )
        # Counted before anything is built: a forged or mistyped config must not allocate GBs.
        n_features = math.comb(self.n_inputs + self.degree, self.degree)
        if n_features > MAX_FEATURES:
            raise ValueError(
                f"a degree-{self.degree} library in {self.n_inputs} inputs has {n_features:,} "
                f"features; at most {MAX_FEATURES:,} are allowed"
            )
        rows = [
            np.bincount(np.asarray(combo, dtype=np.int64), minlength=self.n_inputs)
            for d in range(0 if self.include_bias else 1, self.degree + 1)
            for combo in itertools.combinations_with_replacement(range(self.n_inputs), d)
        ]
        powers = np.stack(rows).astype(np.int64)
        if self.parameter_degree is not None:
            powers = powers[powers[:, list(self.parameter_inputs)].sum(1) <= self.parameter_degree]
            if len(powers) == 0:
                raise ValueError("parameter_degree leaves no features (only the bias was allowed)")
        # Slot j, feature f: which column of [1, x] to multiply in; 0 (the constant) pads monomials
        # of lower degree. Derived from powers, not stored in checkpoints.
        factors = np.zeros((len(powers), max(self.degree, 1)), dtype=np.int64)
        for f, row in enumerate(powers):
            idx = np.repeat(np.arange(1, self.n_inputs + 1), row)
            factors[f, : len(idx)] = idx
        self.register_buffer("powers", torch.from_numpy(powers), persistent=False)
        self.register_buffer("_factors", torch.from_numpy(factors.T.copy()), persistent=False)
        # Feature f's entry in the flattened tensor T[p, q, r, ...] over [1, x]: its factors
        # (sorted, so each monomial has one entry) read as digits in base n_inputs + 1.
        entry = np.ravel_multi_index(tuple(factors.T), (self.n_inputs + 1,) * factors.shape[1])
        self.register_buffer("_entries", torch.from_numpy(entry), persistent=False)

    @property
    def n_features(self) -> int:
        return self.powers.shape[0]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Evaluate the monomials.

        Args:
            x: ``(..., n_inputs)`` floating-point tensor (not modified).

        Returns:
            ``(..., n_features)`` tensor of the same dtype and device.
        """
        self._check_input(x)
        # Inputs first, (n_inputs + 1, ...): gathering whole rows (and scattering them back in the
        # backward pass) is several times faster than gathering columns of (..., n_inputs + 1).
        rows = x.movedim(-1, 0)
        padded = torch.cat([rows.new_ones((1, *rows.shape[1:])), rows])
        out = padded.index_select(0, self._factors[0])
        for factor in self._factors[1:]:
            out = out * padded.index_select(0, factor)
        return out.movedim(0, -1)

    def combine(self, x: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
        """``Theta(x) @ weight``, without forming ``Theta`` where that is cheaper.

        The law ``sum_f w_f prod_j [1, x]_{factor_j(f)}`` is the coefficient tensor
        ``T[p, q, r]`` (``w_f`` at feature ``f``'s sorted factors, zeros elsewhere) contracted
        with ``y = [1, x]`` once per slot: ``((y . T) . y) . y``. That is ``(n_inputs + 1)^degree``
        multiply-adds per row and output, in one matmul and small reductions, against
        ``n_features * (degree + n_outputs)`` for the features (gathered, multiplied and kept
        for the backward pass). So the tensor is used where its work is at most twice the
        features' and the features of the batch would be large (``rows * n_features >=
        2^18``): a shared law on a lattice (64 windows of 9 inputs, 220 monomials, batch 256:
        4x faster forward and backward, ``benchmarks/scale_updates.py``), not the per-actuator
        laws, whose many outputs share the features. Exact to rounding, gradients included.

        Args:
            x: ``(..., n_inputs)`` floating-point tensor.
            weight: ``(n_features, n_outputs)`` coefficients, of ``x``'s dtype and device.

        Returns:
            ``(..., n_outputs)``.
        """
        self._check_input(x)
        n_outputs = weight.shape[-1]
        slots, width = self._factors.shape[0], self.n_inputs + 1
        rows = x.numel() // self.n_inputs
        tensor_work = width**slots * n_outputs
        if tensor_work > 2 * self.n_features * (slots + n_outputs) or (
            rows * self.n_features < 2**18
        ):
            return self(x) @ weight
        tensor = weight.new_zeros(width**slots, n_outputs).index_add(0, self._entries, weight)
        y = torch.cat([x.new_ones((*x.shape[:-1], 1)), x], dim=-1).reshape(rows, width)
        out = y @ tensor.reshape(width, -1)  # (rows, width^(slots - 1) n_outputs)
        for _ in range(slots - 1):
            out = (out.reshape(rows, width, -1) * y[:, :, None]).sum(1)
        return out.reshape(*x.shape[:-1], n_outputs)

    def symbolic(self, variables: Sequence[sympy.Expr] | None = None) -> list[sympy.Expr]:
        variables = self.symbols() if variables is None else tuple(variables)
        return [
            sympy.Mul(*(v ** int(p) for v, p in zip(variables, row, strict=True)))
            for row in self.powers.tolist()
        ]

    def _kwargs(self) -> dict[str, Any]:
        return {
            "n_inputs": self.n_inputs,
            "degree": self.degree,
            "input_names": list(self.input_names),
            "include_bias": self.include_bias,
            "parameter_inputs": list(self.parameter_inputs),
            "parameter_degree": self.parameter_degree,
        }

    def extra_repr(self) -> str:
        cap = "" if self.parameter_degree is None else f", parameter_degree={self.parameter_degree}"
        return (
            f"{super().extra_repr()}, degree={self.degree}, include_bias={self.include_bias}{cap}"
        )


class FourierLibrary(Library):
    """Sines and cosines of integer multiples of each input: ``sin(k x_i), cos(k x_i)``.

    Column order is pysindy's: for ``k = 1..n_frequencies``, for each input, ``sin`` then ``cos``
    (``2 * n_frequencies * n_inputs`` columns). Inputs are in radians.

    Args:
        n_inputs: Number of input variables, >= 1.
        n_frequencies: Highest multiple ``k``, >= 1.
        input_names: Identifiers of the inputs (default ``x1..xn``).

    Attributes:
        wavenumbers: Integer tensor ``(n_features, n_inputs)``; feature ``f`` is a sine (where
            ``is_sine[f]``) or a cosine of ``wavenumbers[f] . x``.
        is_sine: Bool tensor ``(n_features,)``.
    """

    kind = "fourier"

    def __init__(
        self, n_inputs: int, n_frequencies: int = 1, input_names: Sequence[str] | None = None
    ) -> None:
        super().__init__(n_inputs, input_names)
        self.n_frequencies = check_int("n_frequencies", n_frequencies, 1)
        # Rows k * e_i, k-major, each twice (sin then cos).
        multiples = np.arange(1, self.n_frequencies + 1, dtype=np.int64)[:, None]
        wavenumbers = np.repeat(
            np.kron(multiples, np.eye(self.n_inputs, dtype=np.int64)), 2, axis=0
        )
        is_sine = np.tile([True, False], len(wavenumbers) // 2)
        self.register_buffer("wavenumbers", torch.from_numpy(wavenumbers), persistent=False)
        self.register_buffer("is_sine", torch.from_numpy(is_sine), persistent=False)

    @property
    def n_features(self) -> int:
        return self.wavenumbers.shape[0]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Evaluate the harmonics.

        Args:
            x: ``(..., n_inputs)`` floating-point tensor in radians (not modified).

        Returns:
            ``(..., n_features)`` tensor of the same dtype and device.
        """
        self._check_input(x)
        phase = x @ self.wavenumbers.to(x.dtype).T
        return torch.where(self.is_sine, torch.sin(phase), torch.cos(phase))

    def symbolic(self, variables: Sequence[sympy.Expr] | None = None) -> list[sympy.Expr]:
        variables = self.symbols() if variables is None else tuple(variables)
        out = []
        for row, sine in zip(self.wavenumbers.tolist(), self.is_sine.tolist(), strict=True):
            phase = sympy.Add(*(k * v for k, v in zip(row, variables, strict=True)))
            out.append(sympy.sin(phase) if sine else sympy.cos(phase))
        return out

    def _kwargs(self) -> dict[str, Any]:
        return {
            "n_inputs": self.n_inputs,
            "n_frequencies": self.n_frequencies,
            "input_names": list(self.input_names),
        }


def observation_library_size(
    n_inputs: int, degree: int = 3, n_parameters: int = 0, parameter_degree: int | None = None
) -> int:
    """How many features :func:`observation_library` would have, counted without building it:
    the monomials of total degree ``<= degree`` in ``n_inputs - n_parameters`` state inputs and
    ``n_parameters`` parameters whose joint degree is at most ``parameter_degree``."""
    n_state = n_inputs - n_parameters
    cap = degree if parameter_degree is None else min(parameter_degree, degree)
    # parameter monomials of degree j, times state monomials of degree <= degree - j
    parameter_monomials = [1] + [math.comb(n_parameters + j - 1, j) for j in range(1, cap + 1)]
    return sum(
        count * math.comb(n_state + degree - j, degree - j)
        for j, count in enumerate(parameter_monomials)
    )


def observation_library(
    input_names: Sequence[str],
    degree: int = 3,
    n_parameters: int = 0,
    parameter_degree: int | None = None,
) -> PolynomialLibrary:
    """The polynomial library of a control law's inputs: the state's (sensors, or a local
    window), then ``n_parameters`` parameters whose joint degree ``parameter_degree`` caps.

    The one builder of the laws' libraries: the per-actuator laws of training and
    distillation, the shared local law and the Stable-Baselines3 policy all call it.

    Args:
        input_names: One identifier per input column (``m1..m8, mu``), the parameters last.
        degree: Maximum total degree, >= 0.
        n_parameters: How many of the last inputs are parameters, >= 0.
        parameter_degree: Highest total degree of the parameters in a monomial (``None``: no
            cap beyond ``degree``).

    Returns:
        A :class:`PolynomialLibrary` on ``len(input_names)`` inputs.
    """
    n_inputs = len(input_names)
    n_parameters = check_int("n_parameters", n_parameters, 0, n_inputs)
    return PolynomialLibrary(
        n_inputs,
        degree=degree,
        input_names=list(input_names),
        parameter_inputs=range(n_inputs - n_parameters, n_inputs),
        parameter_degree=parameter_degree,
    )


class ConcatLibrary(Library):
    """Several libraries' columns side by side, e.g. ``PolynomialLibrary(..) + FourierLibrary(..)``.

    Args:
        libraries: At least one library (or library config); all must share ``input_names``.
            Nested concatenations are flattened.
    """

    kind = "concat"

    def __init__(self, libraries: Sequence[Library | Mapping[str, Any]]) -> None:
        parts = [library_from_config(lib) if isinstance(lib, Mapping) else lib for lib in libraries]
        parts = [
            p for lib in parts for p in (lib.parts if isinstance(lib, ConcatLibrary) else [lib])
        ]
        if not parts:
            raise ValueError("libraries must contain at least one library")
        names = {p.input_names for p in parts}
        if len(names) != 1:
            raise ValueError(f"libraries must share input_names, got {sorted(names)}")
        super().__init__(parts[0].n_inputs, parts[0].input_names)
        self.parts = nn.ModuleList(parts)

    @property
    def n_features(self) -> int:
        return sum(p.n_features for p in self.parts)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Concatenate the parts' features: ``(..., n_inputs) -> (..., n_features)``."""
        self._check_input(x)
        return torch.cat([p(x) for p in self.parts], dim=-1)

    def symbolic(self, variables: Sequence[sympy.Expr] | None = None) -> list[sympy.Expr]:
        return [f for p in self.parts for f in p.symbolic(variables)]

    def _kwargs(self) -> dict[str, Any]:
        return {"libraries": [p.config() for p in self.parts]}


LIBRARIES: dict[str, type[Library]] = {
    cls.kind: cls for cls in (PolynomialLibrary, FourierLibrary, ConcatLibrary)
}


def library_from_config(config: Mapping[str, Any]) -> Library:
    """Rebuild a library from ``Library.config()``.

    Raises:
        ValueError: If ``config["type"]`` is not a key of ``LIBRARIES``.
    """
    kwargs = dict(config)
    kind = kwargs.pop("type", None)
    if kind not in LIBRARIES:
        raise ValueError(f"library type must be one of {sorted(LIBRARIES)}, got {kind!r}")
    return LIBRARIES[kind](**kwargs)
