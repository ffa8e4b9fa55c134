"""The linear-in-features model ``Theta(s) (Xi . Z)`` shared by the actor and the regressor."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

import torch
from torch import nn

from sparsepolicy.policies._validation import check_int, check_number
from sparsepolicy.policies.equations import Equations, build_equations
from sparsepolicy.policies.gates import HardConcreteGate
from sparsepolicy.policies.libraries import Library, library_from_config

__all__ = ["DEFAULT_L1_THRESHOLD", "SPARSITIES", "ActiveTerms", "SparseDictionary"]

SPARSITIES = ("l0", "l1", "none")

# L1 drives coefficients towards zero but Adam leaves them jittering around it at about the
# learning rate (3e-4 in TD3); terms below this magnitude are read as zero by default.
DEFAULT_L1_THRESHOLD = 1e-2


class ActiveTerms(NamedTuple):
    """Which coefficients are in use.

    Attributes:
        count: Number of active coefficients (for a dense network: its parameter count).
        mask: Bool tensor ``(n_features, n_outputs)``, or ``None`` for a dense network.
    """

    count: int
    mask: torch.Tensor | None


class SparseDictionary(nn.Module):
    """``y = Theta(x) (Xi . Z)``: a feature library times a sparse coefficient matrix.

    One hard-concrete gate per coefficient with ``sparsity="l0"`` (sampled in training mode,
    deterministic in eval mode), none with ``"l1"`` or ``"none"``.

    Args:
        library: The feature library, or its ``config()``.
        n_outputs: Number of outputs, >= 1.
        sparsity: ``"l0"``, ``"l1"`` or ``"none"``.
        l0_penalty: ``lambda`` of the L0 penalty ``lambda * E[||Z||_0]`` (paper: 5e-4).
        l1_penalty: ``lambda`` of the L1 penalty ``lambda * ||Xi||_1`` (paper: 5e-3).
        init_bound: ``Xi`` starts uniform in ``+-init_bound`` (0: all zeros); ``None``: like
            ``nn.Linear``, ``+-1/sqrt(n_features)``.

    Attributes:
        xi: Coefficient parameter ``(n_features, n_outputs)``.
        gate: ``HardConcreteGate`` of the same shape, or ``None``.
    """

    def __init__(
        self,
        library: Library | Mapping[str, Any],
        n_outputs: int,
        sparsity: str = "l0",
        l0_penalty: float = 5e-4,
        l1_penalty: float = 5e-3,
        init_bound: float | None = None,
    ) -> None:
        super().__init__()
        if sparsity not in SPARSITIES:
            raise ValueError(f"sparsity must be one of {SPARSITIES}, got {sparsity!r}")
        self.library = library_from_config(library) if isinstance(library, Mapping) else library
        self.sparsity = sparsity
        self.l0_penalty = check_number("l0_penalty", l0_penalty)
        self.l1_penalty = check_number("l1_penalty", l1_penalty)
        n_outputs = check_int("n_outputs", n_outputs, 1)
        n_features = self.library.n_features
        bound = 1 / math.sqrt(n_features) if init_bound is None else init_bound
        check_number("init_bound", bound)
        self.xi = nn.Parameter(torch.empty(n_features, n_outputs).uniform_(-bound, bound))
        self.gate = HardConcreteGate((n_features, n_outputs)) if sparsity == "l0" else None

    @property
    def n_outputs(self) -> int:
        return self.xi.shape[1]

    def weight(self) -> torch.Tensor:
        """The coefficients the forward pass uses: ``Xi . Z`` with the mode's gates, or ``Xi``."""
        return self.xi if self.gate is None else self.xi * self.gate()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``(..., n_inputs) -> (..., n_outputs)``."""
        return self.library(x) @ self.weight()

    def regularization_loss(self) -> torch.Tensor:
        """The weighted penalty (a scalar tensor): ``l0_penalty * E[L0]``, ``l1_penalty * ||Xi||_1``
        or 0."""
        if self.sparsity == "l0":
            return self.l0_penalty * self.gate.expected_l0()
        if self.sparsity == "l1":
            return self.l1_penalty * self.xi.abs().sum()
        return self.xi.new_zeros(())

    def coefficients(self, threshold: float | None = None) -> torch.Tensor:
        """The test-time coefficient matrix ``(n_features, n_outputs)``, detached.

        ``Xi`` times the deterministic gates, with entries of magnitude below ``threshold`` set to
        zero. ``threshold=None`` means ``DEFAULT_L1_THRESHOLD`` for L1 and 0 otherwise (L0 gives
        exact zeros by itself).
        """
        if threshold is None:
            threshold = DEFAULT_L1_THRESHOLD if self.sparsity == "l1" else 0.0
        threshold = check_number("threshold", threshold)
        with torch.no_grad():
            w = self.xi if self.gate is None else self.xi * self.gate.deterministic()
            return w.masked_fill(w.abs() < threshold, 0.0)

    def active_terms(self, threshold: float | None = None) -> ActiveTerms:
        """Count and mask of the nonzero entries of ``coefficients(threshold)``."""
        mask = self.coefficients(threshold) != 0
        return ActiveTerms(int(mask.sum()), mask)

    def equations(
        self,
        output_names: Sequence[str],
        *,
        squash: bool,
        scale: float = 1.0,
        precision: int = 3,
        threshold: float | None = None,
        physical: Mapping[str, float] | None = None,
    ) -> Equations:
        """The test-time model as closed-form laws (see ``build_equations``)."""
        return build_equations(
            self.library,
            self.coefficients(threshold).cpu().double().numpy(),
            output_names,
            squash=squash,
            scale=scale,
            physical=physical,
            precision=precision,
        )
