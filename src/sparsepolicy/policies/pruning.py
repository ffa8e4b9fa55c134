"""Pruning a sparse dictionary model to a term budget, by each term's contribution.

A term's *contribution* to output ``j`` is ``|xi_fj| * rms(Theta_f)``: the RMS size of the term
on a set of states. Monomials have very different scales (``m^3`` on a state of size 3 is 27
times ``m``), so raw ``|xi|`` would rank them wrongly; the contribution is the term's share of
the output, in the output's units (SINDy's normalised thresholding, and what the L0 policy's
dominant terms look like in the few-term issue's table).

Pruning ranks the active terms by contribution, keeps a budget (per output or in total) and
fixes the model's mask (``SparseDictionary.fix_mask``): from then on the law has exactly those
terms, its coefficients can be fine-tuned, and the pruned ones never come back.
"""

from __future__ import annotations

from typing import Any

import torch

from sparsepolicy.policies._validation import check_int
from sparsepolicy.policies.dictionary import SparseDictionary

__all__ = [
    "BUDGET_SCOPES",
    "REFIT_CLIP",
    "SELECTIONS",
    "budget_mask",
    "greedy_mask",
    "prune",
    "term_contributions",
]

#: Where a term budget applies: to each output (actuator) or to the whole law.
BUDGET_SCOPES = ("actuator", "total")


def _dictionary(model: Any) -> SparseDictionary:
    dictionary = (
        model if isinstance(model, SparseDictionary) else getattr(model, "dictionary", None)
    )
    if not isinstance(dictionary, SparseDictionary):
        raise ValueError(
            "model must be a SparseDictionary or have one as .dictionary (a sparse "
            f"polynomial actor); got {type(model).__name__}"
        )
    return dictionary


def _rows(model: Any, states: torch.Tensor) -> torch.Tensor:
    """The rows the model's dictionary sees for ``states``: a model with
    ``dictionary_inputs`` (an actor) maps its observations ``(N, obs_dim)`` (a local law:
    ``(N Na, W + K)``); a bare dictionary sees ``states`` as they are."""
    dictionary = _dictionary(model)
    maps = hasattr(model, "dictionary_inputs")
    width = model.obs_dim if maps else dictionary.library.n_inputs
    states = torch.as_tensor(states)
    if states.ndim != 2 or len(states) == 0 or states.shape[1] != width:
        raise ValueError(f"states must have shape (N >= 1, {width}), got {tuple(states.shape)}")
    states = states.to(dictionary.xi.dtype)
    with torch.no_grad():
        return model.dictionary_inputs(states) if maps else states


def term_contributions(model: Any, states: torch.Tensor) -> torch.Tensor:
    """``|coefficients| * rms(Theta(states))``, one per term, ``(n_features, n_outputs)``.

    Args:
        model: A ``SparseDictionary`` or a model holding one as ``.dictionary``.
        states: ``(N, obs_dim)`` observations the model sees (``(N, n_inputs)`` for a bare
            dictionary), ``N >= 1`` (on-policy states for a policy: the states its own
            closed loop visits).

    Returns:
        Float64 contributions; exactly zero for inactive terms.
    """
    dictionary = _dictionary(model)
    rows = _rows(model, states)
    with torch.no_grad():
        theta = dictionary.library(rows).double()
        rms = theta.square().mean(dim=0).sqrt()
        return dictionary.coefficients().double().abs() * rms[:, None]


def budget_mask(contributions: torch.Tensor, terms: int, per: str = "actuator") -> torch.Tensor:
    """The ``terms`` largest positive contributions, per output column or in total.

    Ties are broken by feature order (stable sort), so the mask is deterministic. Entries with
    zero contribution are never kept, so a column may keep fewer than ``terms``.

    Args:
        contributions: ``(n_features, n_outputs)``, non-negative.
        terms: The budget, >= 1.
        per: ``"actuator"`` (each column keeps ``terms``) or ``"total"``.

    Returns:
        Bool mask ``(n_features, n_outputs)``.
    """
    terms = check_int("terms", terms, 1)
    if per not in BUDGET_SCOPES:
        raise ValueError(f"per must be one of {BUDGET_SCOPES}, got {per!r}")
    if contributions.ndim != 2:
        raise ValueError(f"contributions must be 2-D, got shape {tuple(contributions.shape)}")
    flat = contributions if per == "actuator" else contributions.reshape(-1, 1)
    order = torch.argsort(flat, dim=0, descending=True, stable=True)
    rank = torch.empty_like(order)
    positions = torch.arange(len(flat)).unsqueeze(1).expand_as(order)
    rank.scatter_(0, order, positions)
    keep = (rank < terms) & (flat > 0)
    return keep.reshape(contributions.shape)


#: How the kept terms are chosen (see :func:`prune`).
SELECTIONS = ("contribution", "greedy")

#: The refit's target is the pre-activation clipped to this: beyond it ``tanh`` is within 0.5%
#: of +-1, and a saturated law's huge pre-activations would otherwise dominate the fit.
REFIT_CLIP = 3.0


def _features_and_output(
    dictionary: SparseDictionary, rows: torch.Tensor, clip: float | None
) -> tuple[torch.Tensor, torch.Tensor]:
    """``Theta(rows)`` ``(N, n_features)`` and the test-time output ``(N, n_outputs)``,
    clipped to ``+-clip``, in float64."""
    with torch.no_grad():
        theta = dictionary.library(rows).double()
        output = theta @ dictionary.coefficients().double()
    return theta, output if clip is None else output.clamp(-clip, clip)


def greedy_mask(
    model: Any, states: torch.Tensor, terms: int, clip: float | None = None
) -> torch.Tensor:
    """Forward selection (orthogonal matching pursuit) of ``terms`` active terms per output:
    each step adds the term that most reduces the least-squares residual of the model's own
    output on ``states`` (clipped to ``+-clip``) given the terms already chosen, so redundant,
    correlated terms (``mu`` and ``mu^3`` on a small range) are not both taken.

    Returns:
        Bool mask ``(n_features, n_outputs)``, a subset of the active terms.
    """
    dictionary = _dictionary(model)
    terms = check_int("terms", terms, 1)
    theta, target = _features_and_output(dictionary, _rows(model, states), clip)
    active = dictionary.coefficients() != 0
    keep = torch.zeros(active.shape, dtype=torch.bool)
    for j in range(active.shape[1]):
        candidates = active[:, j].clone()
        residual = target[:, j].clone()
        basis = theta.new_zeros((theta.shape[0], 0))
        for _ in range(min(terms, int(candidates.sum()))):
            # candidates orthogonalised against the chosen terms (Gram-Schmidt on the fly)
            q = theta - basis @ (basis.T @ theta)
            norm = q.square().sum(dim=0)
            usable = candidates & (norm > 1e-12 * norm.max())
            score = torch.where(usable, (q.T @ residual) ** 2 / norm, -1.0)
            best = int(torch.argmax(score))
            if score[best] < 0:  # the rest lie in the span of the chosen terms
                break
            keep[best, j], candidates[best] = True, False
            unit = q[:, best] / norm[best].sqrt()
            basis = torch.cat([basis, unit[:, None]], dim=1)
            residual = residual - unit * (unit @ residual)
    return keep


def prune(
    model: Any,
    states: torch.Tensor,
    terms: int,
    per: str = "actuator",
    selection: str = "contribution",
) -> torch.Tensor:
    """Keep ``terms`` terms of ``model`` (per actuator or in total), chosen on ``states``, and
    fix the mask (gates off, no penalty from then on).

    Args:
        model: A sparse polynomial actor or a ``SparseDictionary``.
        states: ``(N, n_inputs)`` on-policy states.
        terms: Term budget, >= 1.
        per: ``"actuator"`` or ``"total"``.
        selection: ``"contribution"``: the largest ``|xi| rms(Theta)``, which keep their
            values; ``"greedy"`` (per actuator only): forward selection on the unpruned
            model's output on ``states`` (clipped to ``+-REFIT_CLIP``, :func:`greedy_mask`),
            and the kept coefficients refitted to it by least squares, so that they also carry
            what the dropped terms correlated with them did.

    Returns:
        The contributions ``(n_features, n_outputs)`` of the terms before pruning.
    """
    dictionary = _dictionary(model)
    if selection not in SELECTIONS:
        raise ValueError(f"selection must be one of {SELECTIONS}, got {selection!r}")
    contributions = term_contributions(model, states)
    if selection == "contribution":
        dictionary.fix_mask(budget_mask(contributions, terms, per))
        return contributions
    if per != "actuator":
        raise ValueError("selection 'greedy' chooses terms per actuator; use per='actuator'")
    theta, target = _features_and_output(dictionary, _rows(model, states), REFIT_CLIP)
    dictionary.fix_mask(greedy_mask(model, states, terms, REFIT_CLIP))
    refit = torch.zeros_like(contributions)
    for j, kept in enumerate(dictionary.mask.T):
        columns = torch.nonzero(kept).flatten()
        if len(columns):
            fit = torch.linalg.lstsq(theta[:, columns], target[:, j : j + 1]).solution
            refit[columns, j] = fit[:, 0]
    with torch.no_grad():
        dictionary.xi.copy_(refit.to(dictionary.xi.dtype))
    return contributions
