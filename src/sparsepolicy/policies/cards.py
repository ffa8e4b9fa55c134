"""Law cards: each actuator's law with each term's contribution, the terms grouped by kind.

The kind of a term is read from the law itself, from the variables its feature contains:

- ``constant``: the bias;
- ``feed-forward``: parameters only (``mu``, ``mu^3``): acts whatever the state;
- ``collocated``: the actuator's own (nearest) sensor only (``m4``, ``m4^3``): local feedback;
- ``collocated x parameter``: own sensor times parameters (``m4 mu^2``): a gain scheduled by
  the parameter;
- ``non-local``: other sensors (possibly with the own one), no parameter (``m3 m5``);
- ``non-local x parameter``: other sensors times parameters.

A term's contribution is its RMS size on on-policy states, ``|xi| rms(Theta_f)``
(``pruning.term_contributions``); its share is that over the sum for the law.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import sympy

from sparsepolicy.policies.equations import Equations, build_equations, term_text

__all__ = ["KINDS", "CardTerm", "LawCard", "law_cards", "term_kind"]

KINDS = (
    "collocated",
    "collocated x parameter",
    "feed-forward",
    "constant",
    "non-local",
    "non-local x parameter",
)


def term_kind(variables: set[str], own: str, parameters: set[str]) -> str:
    """The kind of a term whose feature contains ``variables`` (input names), see ``KINDS``."""
    sensors = variables - parameters
    if not variables:
        return "constant"
    if not sensors:
        return "feed-forward"
    suffix = " x parameter" if variables & parameters else ""
    return ("collocated" if sensors == {own} else "non-local") + suffix


@dataclass(frozen=True)
class CardTerm:
    """One term of a law on a card.

    Attributes:
        coefficient: The coefficient in the law's variables (physical parameters if asked).
        text: The feature, pysindy style (``m4 mu^2``; ``1`` for the bias).
        latex: The feature in LaTeX.
        kind: One of ``KINDS``.
        contribution: RMS size of the term on the states, in the units of the pre-activation.
        share: ``contribution`` over the law's total, in ``[0, 1]``.
    """

    coefficient: float
    text: str
    latex: str
    kind: str
    contribution: float
    share: float


@dataclass(frozen=True)
class LawCard:
    """One actuator's law: its LaTeX, its terms by contribution, and the share of each kind.

    Attributes:
        name: The output, e.g. ``a4``.
        own: The actuator's own (nearest) sensor input, e.g. ``m4``.
        latex: The whole law in LaTeX.
        terms: Largest contribution first.
    """

    name: str
    own: str
    latex: str
    terms: tuple[CardTerm, ...]

    def shares(self) -> dict[str, float]:
        """Share of each kind present, largest first."""
        out: dict[str, float] = {}
        for t in self.terms:
            out[t.kind] = out.get(t.kind, 0.0) + t.share
        return dict(sorted(out.items(), key=lambda kv: -kv[1]))

    def markdown(self, precision: int = 3) -> str:
        """The card as Markdown: the law in display math, then a table by kind."""
        lines = [f"**{self.name}** (own sensor `{self.own}`)", "", f"$${self.latex}$$", ""]
        lines += ["| kind | share | terms (share) |", "|---|---:|---|"]
        for kind, share in self.shares().items():
            terms = ", ".join(
                f"{t.coefficient:+.{precision}f} {t.text} ({100 * t.share:.0f}%)"
                for t in self.terms
                if t.kind == kind
            )
            lines.append(f"| {kind} | {100 * share:.0f}% | {terms} |")
        return "\n".join(lines)


def law_cards(
    library,
    coefficients: np.ndarray,
    contributions: np.ndarray,
    output_names: Sequence[str],
    own_inputs: Sequence[str],
    parameter_names: Sequence[str],
    *,
    scale: float = 1.0,
    physical: Mapping[str, float] | None = None,
    precision: int = 3,
    latex: Sequence[str] | None = None,
) -> list[LawCard]:
    """One ``LawCard`` per output of a ``tanh`` law ``scale tanh(Theta(s) coefficients)``.

    Args:
        library: The feature library.
        coefficients: ``(n_features, n_outputs)``, exact zeros are absent terms.
        contributions: ``(n_features, n_outputs)`` RMS contributions of the terms.
        output_names: One per output.
        own_inputs: Per output, the input name of its own (nearest) sensor.
        parameter_names: The inputs that are parameters.
        scale: The factor in front of ``tanh``.
        physical: ``{input: s}`` to write the law in the physical parameter.
        precision: Decimals of the LaTeX law.
        latex: Per output, the law's LaTeX to show (a law collapsed through identities among
            its variables); default: the law of ``coefficients`` as it is.
    """
    coefficients = np.asarray(coefficients, dtype=np.float64)
    contributions = np.asarray(contributions, dtype=np.float64)
    if contributions.shape != coefficients.shape:
        raise ValueError(
            f"contributions must have the coefficients' shape {coefficients.shape}, "
            f"got {contributions.shape}"
        )
    if len(own_inputs) != len(output_names):
        raise ValueError(f"own_inputs must have one entry per output ({len(output_names)})")
    equations: Equations = build_equations(
        library,
        coefficients,
        output_names,
        squash=True,
        scale=scale,
        physical=physical,
        precision=precision,
    )
    symbols = library.symbols()
    physical = dict(physical or {})
    variables = [sympy.Float(physical[s.name]) * s if s.name in physical else s for s in symbols]
    features = library.symbolic(variables)
    parameters = set(parameter_names)
    latex_rows = list(latex) if latex is not None else equations.latex().split(" \\\\\n")
    cards = []
    for j, name in enumerate(output_names):
        active = np.flatnonzero(coefficients[:, j])
        total = contributions[active, j].sum() or 1.0
        terms = []
        for f in active:
            number, feature = (sympy.Float(coefficients[f, j]) * features[f]).as_coeff_Mul()
            present = {s.name for s in feature.free_symbols}
            terms.append(
                CardTerm(
                    coefficient=float(number),
                    text=term_text(feature, symbols),
                    latex=sympy.latex(feature),
                    kind=term_kind(present, own_inputs[j], parameters),
                    contribution=float(contributions[f, j]),
                    share=float(contributions[f, j] / total),
                )
            )
        terms.sort(key=lambda t: -t.contribution)
        cards.append(LawCard(name, own_inputs[j], latex_rows[j], tuple(terms)))
    return cards
