"""Learned laws as data: sympy expressions built from a library's features and a coefficient matrix.

Nothing here parses strings. The text and LaTeX renderings, the sympy expressions and the numpy
callable all come from the same list of ``(coefficient, feature)`` terms, so they cannot drift
apart (the failure pysindy users report in #315 and #538). Laws whose variables obey identities
(KS's local forcing features: ``fc^2 + fs^2 = mu^2``) are printed collapsed through them: the
collapsed law is another such list of terms (:attr:`Equations.simplified`), with its own
callable, equal to the law wherever the identities hold.
"""

from __future__ import annotations

import functools
import itertools
import math
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import sympy
from sympy.core.sorting import default_sort_key
from sympy.printing.precedence import PRECEDENCE
from sympy.printing.str import StrPrinter

from sparsepolicy.policies._validation import check_int

if TYPE_CHECKING:
    from sparsepolicy.policies.libraries import Library

__all__ = [
    "Equations",
    "Law",
    "Term",
    "build_equations",
    "latex_name",
    "physical_note",
    "term_text",
]

#: A sensor's name: ``m`` and its index (``m0``, ``m12``, ``mL1``, ``mN``, ``mSE``).
_SENSOR_NAME = re.compile(r"m([0-9]+|[A-Z]+[0-9]*)")


def latex_name(name: str) -> str:
    r"""LaTeX of a variable's name: a sensor's ``m`` and index as ``m_{index}`` (``m_{0}``,
    ``m_{L1}``, ``m_{N}``, where sympy writes ``mL_{1}`` and ``mN``), any other as sympy writes
    it (``\mu``, ``a_{4}``, ``Re_{c}``)."""
    sensor = _SENSOR_NAME.fullmatch(name)
    return f"m_{{{sensor[1]}}}" if sensor else sympy.latex(sympy.Symbol(name))


def _ordered_factors(expr: sympy.Expr, rank: Mapping[sympy.Symbol, int]) -> list[sympy.Expr]:
    """Factors of a product in input-column order (sympy's order puts ``m10`` before ``m2``)."""

    def key(factor: sympy.Expr) -> tuple[int, tuple]:
        base = factor.base if factor.is_Pow else factor
        return rank.get(base, len(rank)), default_sort_key(factor)

    return sorted(sympy.Mul.make_args(expr), key=key)


class _TextPrinter(StrPrinter):
    """pysindy-style text: factors in input order joined by spaces, powers as ``x^2``."""

    def __init__(self, symbols: Sequence[sympy.Symbol]) -> None:
        super().__init__()
        self._rank = {s: i for i, s in enumerate(symbols)}

    def _print_Mul(self, expr: sympy.Mul) -> str:
        coeff, rest = expr.as_coeff_Mul()
        words = [self._print(f) for f in _ordered_factors(rest, self._rank)]
        if coeff == -1:
            words[0] = "-" + words[0]
        elif coeff != 1:
            words.insert(0, self._print(coeff))
        return " ".join(words)

    def _print_Pow(self, expr: sympy.Pow) -> str:
        return f"{self.parenthesize(expr.base, PRECEDENCE['Pow'])}^{self._print(expr.exp)}"

    def _print_Float(self, expr: sympy.Float) -> str:
        return f"{float(expr):g}"


def term_text(expr: sympy.Expr, symbols: Sequence[sympy.Symbol]) -> str:
    """pysindy-style text of a feature, e.g. ``m1 m3``, ``mu^3``, ``sin(2 x1)``, ``1``.

    Args:
        expr: A sympy product of the ``symbols`` (or a function of them).
        symbols: The inputs in column order; factors are written in this order.
    """
    return _TextPrinter(symbols).doprint(expr)


def physical_note(physical: Mapping[str, float]) -> list[str]:
    """The line under a law written in physical parameters (none if it is not)."""
    if not physical:
        return []
    names = ", ".join(physical)
    carried = ", ".join(f"{s:g} {n}" for n, s in physical.items())
    return [f"(in physical {names}; the observation carries {carried})"]


def _format_coefficient(value: float, precision: int, latex: bool = False) -> str:
    """``precision`` decimals as in the paper's eq. (17); significant digits if that rounds to 0."""
    text = f"{value:.{precision}f}"
    if value != 0 and float(text) == 0:
        text = f"{value:.{max(precision, 1)}g}"
        if latex and "e" in text:
            mantissa, exponent = text.split("e")
            text = rf"{mantissa} \cdot 10^{{{int(exponent)}}}"
    return text


@dataclass(frozen=True)
class Term:
    """One term ``coefficient * feature`` of a law.

    Attributes:
        coefficient: The number in front, in the variables of the law (observed or physical).
        feature: A sympy product of the variables with unit numeric factor (``1`` for the bias).
    """

    coefficient: float
    feature: sympy.Expr


@dataclass(frozen=True)
class Law:
    """The law of one output: ``name = scale * tanh(sum of terms)`` (or the plain sum).

    Attributes:
        name: The output's name, e.g. ``a4``.
        terms: The active terms, largest ``|coefficient|`` first.
    """

    name: str
    terms: tuple[Term, ...]


class Equations:
    """The laws of all outputs of a sparse dictionary model.

    ``str(eqs)`` gives text like ``a4 = tanh(-7.524 m4 + 0.226 m3^2 - 2.128 m3 m7)``;
    ``eqs.latex()`` the same in LaTeX; ``eqs.sympy`` one sympy expression per output (with full
    precision coefficients, rounding is only for display); ``eqs.to_callable()`` a numpy function.
    With ``identities``, the text and LaTeX are those of :attr:`simplified` (the laws collapsed
    through them; ``text(simplified=False)`` and ``latex(simplified=False)`` give the laws as
    they are), while ``laws``, ``sympy`` and the callable stay the exact laws.

    Attributes:
        laws: One ``Law`` per output, in output order.
        symbols: The input variables in column order (the callable's columns).
        squash: Whether the sum goes through ``tanh`` (actors) or not (regressors).
        scale: Factor in front of ``tanh`` (the actor's ``action_scale``).
        physical: ``{name: scale}`` of inputs expressed in the physical parameter, where the
            observed column is ``scale * physical``; empty if all are the observed values.
        precision: Decimals shown in text and LaTeX.
        identities: Polynomials in ``symbols`` and further variables that vanish wherever the
            laws are used (KS's ``fc**2 + fs**2 - mu**2``).
    """

    def __init__(
        self,
        laws: Sequence[Law],
        symbols: Sequence[sympy.Symbol],
        *,
        squash: bool,
        scale: float = 1.0,
        physical: Mapping[str, float] | None = None,
        precision: int = 3,
        identities: Sequence[sympy.Expr] = (),
    ) -> None:
        self.laws = tuple(laws)
        self.symbols = tuple(symbols)
        self.squash = squash
        self.scale = float(scale)
        self.physical = dict(physical or {})
        self.precision = precision
        self.identities = tuple(identities)

    @functools.cached_property
    def sympy(self) -> list[sympy.Expr]:
        """One sympy expression per output, in the variables of ``symbols`` (built once)."""
        out = []
        for law in self.laws:
            expr = sympy.Add(*(sympy.Float(t.coefficient) * t.feature for t in law.terms))
            if self.squash:
                expr = sympy.tanh(expr)
            if self.scale != 1.0:
                expr = sympy.Float(self.scale) * expr
            out.append(expr)
        return out

    @functools.cached_property
    def simplified(self) -> Equations:
        """The laws collapsed through ``identities`` (this object if there are none): each the
        same function wherever the identities hold, written with the fewest terms (see
        :func:`_collapse`). Its ``symbols`` are ``symbols``, then the identities' other
        variables in name order (KS: ``mu``): the columns of its callable."""
        if not self.identities:
            return self
        variables = set().union(*(identity.free_symbols for identity in self.identities))
        extra = sorted(variables - set(self.symbols), key=lambda s: s.name)
        symbols = (*self.symbols, *extra)
        laws = [Law(law.name, _collapse(law.terms, self.identities, symbols)) for law in self.laws]
        return Equations(
            laws,
            symbols,
            squash=self.squash,
            scale=self.scale,
            physical=self.physical,
            precision=self.precision,
        )

    def _render(self, law: Law, latex: bool) -> str:
        rank = {s: i for i, s in enumerate(self.symbols)}
        if latex:
            names = {s: latex_name(s.name) for s in self.symbols}
            render = functools.partial(sympy.latex, symbol_names=names)
        else:
            render = _TextPrinter(self.symbols).doprint
        pieces = []
        for i, term in enumerate(law.terms):
            body = _format_coefficient(abs(term.coefficient), self.precision, latex)
            if term.feature != 1:
                factors = _ordered_factors(term.feature, rank)
                body += " " + " ".join(render(f) for f in factors)
            negative = term.coefficient < 0
            if i == 0:
                pieces.append(f"-{body}" if negative else body)
            else:
                pieces.append(f" {'-' if negative else '+'} {body}")
        inner = "".join(pieces) or "0"
        name = sympy.latex(sympy.Symbol(law.name)) if latex else law.name
        if not self.squash:
            return f"{name} = {inner}"
        tanh = rf"\tanh\left({inner}\right)" if latex else f"tanh({inner})"
        prefix = "" if self.scale == 1.0 else f"{self.scale:g} "
        return f"{name} = {prefix}{tanh}"

    def text(self, simplified: bool = True) -> str:
        """The laws as text, one per line, collapsed through the identities unless
        ``simplified`` is false (``str(eqs)`` is ``eqs.text()``)."""
        shown = self.simplified if simplified else self
        lines = [shown._render(law, latex=False) for law in shown.laws]
        return "\n".join(lines + physical_note(self.physical))

    def __str__(self) -> str:
        return self.text()

    def __repr__(self) -> str:
        return str(self)

    def latex(self, simplified: bool = True) -> str:
        r"""The laws in LaTeX, one per line, joined by ``\\`` (wrap in ``cases`` or ``aligned``),
        collapsed through the identities unless ``simplified`` is false."""
        shown = self.simplified if simplified else self
        return " \\\\\n".join(shown._render(law, latex=True) for law in shown.laws)

    def to_callable(self) -> Callable[[np.ndarray], np.ndarray]:
        """A numpy function of the laws (sympy ``lambdify``; no torch needed).

        Returns:
            ``f(s)`` mapping ``(..., n_inputs)`` arrays (columns in ``symbols`` order, physical
            values in the ``physical`` columns) to ``(..., n_outputs)`` float64 arrays.
        """
        # dummify: the arguments are renamed, so an input called `tanh` or `exp` stays a symbol
        # and never shadows the numpy function of the same name
        fn = sympy.lambdify(self.symbols, self.sympy, modules="numpy", dummify=True)
        n_inputs = len(self.symbols)

        def law(s: np.ndarray) -> np.ndarray:
            s = np.asarray(s, dtype=np.float64)
            if s.ndim < 1 or s.shape[-1] != n_inputs:
                raise ValueError(f"input must have shape (..., {n_inputs}), got {s.shape}")
            outputs = fn(*np.moveaxis(s, -1, 0))
            # A law with no active terms is a constant: broadcast it to the batch.
            return np.stack([np.broadcast_to(o, s.shape[:-1]) for o in outputs], axis=-1)

        return law


def _terms(polynomial: sympy.Expr, symbols: Sequence[sympy.Symbol]) -> tuple[Term, ...]:
    """A polynomial in ``symbols`` as its terms, largest ``|coefficient|`` first."""
    terms = [
        Term(float(c), sympy.Mul(*(s**e for s, e in zip(symbols, powers, strict=True))))
        for powers, c in sympy.Poly(polynomial, *symbols).terms()
        if c != 0
    ]
    return tuple(sorted(terms, key=lambda t: -abs(t.coefficient)))


def _collapse(
    terms: Sequence[Term], identities: Sequence[sympy.Expr], symbols: Sequence[sympy.Symbol]
) -> tuple[Term, ...]:
    """The sum of ``terms`` written with the fewest terms modulo the ``identities``.

    The candidates are the sum as it is and its normal forms modulo the identities' Groebner
    basis in the lex orders that put one variable of each identity first (KS: ``fs^2`` as
    ``mu^2 - fc^2``, or ``fc^2`` as ``mu^2 - fs^2``): each the same polynomial wherever the
    identities hold, with like terms merged. Of those with the fewest terms, the one with the
    smallest sum of ``|coefficient|`` (the least cancellation), the sum as it is on a tie.

    Args:
        terms: A polynomial law's terms.
        identities: Polynomials in ``symbols`` that vanish where the law is used.
        symbols: Every variable of the terms and identities.
    """
    total = sympy.Add(*(sympy.Float(t.coefficient) * t.feature for t in terms))
    candidates = [tuple(terms)]
    firsts = [sorted(identity.free_symbols, key=default_sort_key) for identity in identities]
    for first in itertools.product(*firsts):
        order = [*dict.fromkeys(first), *(s for s in symbols if s not in first)]
        basis = sympy.groebner(identities, *order, order="lex", domain="RR")
        _, remainder = basis.reduce(total)
        candidates.append(_terms(remainder, symbols))
    return min(candidates, key=lambda c: (len(c), sum(abs(t.coefficient) for t in c)))


def build_equations(
    library: Library,
    coefficients: np.ndarray,
    output_names: Sequence[str],
    *,
    squash: bool,
    scale: float = 1.0,
    physical: Mapping[str, float] | None = None,
    precision: int = 3,
) -> Equations:
    """Read a coefficient matrix on a library as closed-form laws.

    Args:
        library: The feature library (its ``symbolic`` features and ``input_names``).
        coefficients: ``(n_features, n_outputs)`` array; exact zeros are inactive terms.
        output_names: One name per output (``a1..`` for actions).
        squash: Whether the model applies ``tanh`` to the sum.
        scale: Factor in front of ``tanh``.
        physical: ``{input_name: s}`` where the observed column is ``s * physical``; the laws
            are then written in the physical variable (``mu`` instead of the observed ``10 mu``).
        precision: Decimals in text and LaTeX, >= 0.

    Raises:
        ValueError: On a shape mismatch, an unknown input name in ``physical``, a zero or
            non-finite physical scale, or a negative ``precision``.
    """
    coefficients = np.asarray(coefficients, dtype=np.float64)
    if coefficients.shape != (library.n_features, len(output_names)):
        raise ValueError(
            f"coefficients must have shape (n_features={library.n_features}, "
            f"n_outputs={len(output_names)}), got {coefficients.shape}"
        )
    precision = check_int("precision", precision, 0)
    physical = dict(physical or {})
    for name, s in physical.items():
        if name not in library.input_names:
            raise ValueError(
                f"physical keys must be input names {list(library.input_names)}, got {name!r}"
            )
        if not math.isfinite(s) or s == 0:
            raise ValueError(f"physical[{name!r}] must be a finite nonzero scale, got {s!r}")
    symbols = library.symbols()
    variables = [
        sympy.Float(float(physical[s.name])) * s if s.name in physical else s for s in symbols
    ]
    features = library.symbolic(variables)
    laws = []
    for name, column in zip(output_names, coefficients.T, strict=True):
        terms = []
        for f in np.flatnonzero(column):
            number, feature = (sympy.Float(column[f]) * features[f]).as_coeff_Mul()
            terms.append(Term(float(number), feature))
        terms.sort(key=lambda t: -abs(t.coefficient))
        laws.append(Law(name, tuple(terms)))
    return Equations(
        laws, symbols, squash=squash, scale=scale, physical=physical, precision=precision
    )
