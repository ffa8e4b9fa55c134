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

__all__ = ["SPARSITIES", "ActiveTerms", "DictionaryActor", "SparseDictionary"]

SPARSITIES = ("l0", "l1", "none")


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

    Once :meth:`fix_mask` has been called the support is fixed: ``y = Theta(x) (Xi . M)`` with
    the bool ``mask`` ``M`` in both modes, the gates off and no penalty (the kept coefficients
    go on training, the others stay exactly zero). ``mask`` and ``mask_fixed`` are buffers, so
    a saved or checkpointed model keeps its support.

    The test-time coefficients (:meth:`coefficients`) are exactly what the eval-mode forward
    pass multiplies by ``Theta``, so the law read from them is the policy: an L1 model is as
    dense as its coefficients until its mask is fixed (L1 gives no exact zeros by itself).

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
        self.register_buffer("mask", torch.ones(n_features, n_outputs, dtype=torch.bool))
        self.register_buffer("mask_fixed", torch.zeros((), dtype=torch.bool))

    @property
    def n_outputs(self) -> int:
        return self.xi.shape[1]

    @property
    def is_pruned(self) -> bool:
        """Whether the support is fixed (:meth:`fix_mask`)."""
        return bool(self.mask_fixed)

    def weight(self) -> torch.Tensor:
        """The coefficients the forward pass uses: ``Xi . M`` once the mask is fixed, else
        ``Xi . Z`` with the mode's gates (L0) or ``Xi``."""
        if self.is_pruned:
            return self.xi * self.mask
        return self.xi if self.gate is None else self.xi * self.gate()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``(..., n_inputs) -> (..., n_outputs)``."""
        return self.library.combine(x, self.weight())

    def regularization_loss(self) -> torch.Tensor:
        """The weighted penalty (a scalar tensor): ``l0_penalty * E[L0]``,
        ``l1_penalty * ||Xi||_1``, or 0 (``"none"``, or a fixed mask: the support is fixed)."""
        if self.is_pruned or self.sparsity == "none":
            return self.xi.new_zeros(())
        if self.sparsity == "l0":
            return self.l0_penalty * self.gate.expected_l0()
        return self.l1_penalty * self.xi.abs().sum()

    def coefficients(self) -> torch.Tensor:
        """The test-time coefficient matrix ``(n_features, n_outputs)``, detached: what the
        eval-mode forward pass uses (``Xi . M``, ``Xi`` times the deterministic gates, or
        ``Xi``)."""
        with torch.no_grad():
            if self.is_pruned:
                return self.xi * self.mask
            return self.xi.clone() if self.gate is None else self.xi * self.gate.deterministic()

    def active_terms(self) -> ActiveTerms:
        """Count and mask of the nonzero entries of ``coefficients()``."""
        mask = self.coefficients() != 0
        return ActiveTerms(int(mask.sum()), mask)

    def fix_mask(self, keep: torch.Tensor) -> None:
        """Fix the support to ``keep`` (a bool ``(n_features, n_outputs)``) from now on.

        The kept coefficients take their test-time values (L0: ``Xi`` times the deterministic
        gates, so the eval-mode function on the kept terms is unchanged), the others become
        exact zeros, the gates are switched off and the penalty is zero. Terms that are already
        zero stay out of the mask. Fixing again narrows the support (never revives a term).

        Raises:
            ValueError: If ``keep`` is not a bool tensor of the coefficients' shape.
        """
        keep = torch.as_tensor(keep)
        if keep.dtype != torch.bool or keep.shape != self.xi.shape:
            raise ValueError(
                f"keep must be a bool tensor of shape {tuple(self.xi.shape)}, got "
                f"{keep.dtype} {tuple(keep.shape)}"
            )
        with torch.no_grad():
            w = self.coefficients()
            keep = keep.to(self.mask.device) & (w != 0)
            self.xi.copy_(w * keep)
            self.mask.copy_(keep)
            self.mask_fixed.fill_(True)

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        # Files written before the mask existed hold no mask: they are unpruned models.
        if f"{prefix}xi" in state_dict and f"{prefix}mask" not in state_dict:
            state_dict = dict(state_dict)
            state_dict[f"{prefix}mask"] = torch.ones_like(self.mask)
            state_dict[f"{prefix}mask_fixed"] = torch.zeros_like(self.mask_fixed)
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    def equations(
        self,
        output_names: Sequence[str],
        *,
        squash: bool,
        scale: float = 1.0,
        precision: int = 3,
        physical: Mapping[str, float] | None = None,
    ) -> Equations:
        """The test-time model as closed-form laws (see ``build_equations``)."""
        return build_equations(
            self.library,
            self.coefficients().cpu().double().numpy(),
            output_names,
            squash=squash,
            scale=scale,
            physical=physical,
            precision=precision,
        )


class DictionaryActor(nn.Module):
    """What every actor with a sparse dictionary shares: ``a = action_scale tanh(preactivation)``
    and the law's penalty, active terms and support, all from its ``dictionary``.

    Subclasses call ``__init__`` with the sizes, set ``dictionary`` and implement
    ``preactivation``, ``dictionary_inputs`` (the rows the laws see, for pruning), ``law_names``
    and ``equations``.
    """

    dictionary: SparseDictionary

    def __init__(
        self, obs_dim: int, act_dim: int, action_scale: float, init_bound: float | None
    ) -> None:
        super().__init__()
        self.obs_dim = check_int("obs_dim", obs_dim, 1)
        self.act_dim = check_int("act_dim", act_dim, 1)
        self.action_scale = check_number("action_scale", action_scale, positive=True)
        self.init_bound = init_bound

    @property
    def library(self) -> Library:
        """The laws' feature library."""
        return self.dictionary.library

    def preactivation(self, obs: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """``(..., obs_dim) -> (..., act_dim)`` actions in ``[-action_scale, action_scale]``."""
        return self.action_scale * torch.tanh(self.preactivation(obs))

    def batched_preactivation(self, obs: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def forward_with(self, obs: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
        """The actions of ``B`` laws at once: row ``b`` of ``obs`` ``(B, obs_dim)`` under the
        coefficient matrix ``weight[b]`` ``(B, n_features, n_laws)`` (random search runs its
        perturbed laws in one batch); a fixed mask applies to every row, no gate does.
        Returns ``(B, act_dim)``."""
        if self.is_pruned:
            weight = weight * self.dictionary.mask
        return self.action_scale * torch.tanh(self.batched_preactivation(obs, weight))

    def regularization_loss(self) -> torch.Tensor:
        """``l0_penalty * E[L0]`` (L0), ``l1_penalty * ||Xi||_1`` (L1) or 0, a scalar tensor."""
        return self.dictionary.regularization_loss()

    def active_terms(self) -> ActiveTerms:
        """Active coefficients at test time (see ``SparseDictionary.coefficients``)."""
        return self.dictionary.active_terms()

    @property
    def is_pruned(self) -> bool:
        """Whether the support is fixed (:meth:`fix_mask`)."""
        return self.dictionary.is_pruned

    def fix_mask(self, keep: torch.Tensor) -> None:
        """Fix the support to the bool ``keep`` ``(n_features, n_laws)``: gates off, no penalty,
        the kept coefficients go on training (see ``SparseDictionary.fix_mask``)."""
        self.dictionary.fix_mask(keep)
