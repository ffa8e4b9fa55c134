"""Hard-concrete gates for differentiable L0 regularisation (Louizos et al. 2018; paper eq. 9-10).

A gate ``z`` in ``[0, 1]`` is a stretched binary concrete variable clipped to the unit interval:

    u ~ U(0, 1),  s = sigmoid((log u - log(1 - u) + log_alpha) / beta),
    z = clip(s (zeta - gamma) + gamma, 0, 1),

so ``z`` is exactly 0 or exactly 1 with nonzero probability. ``P(z != 0) =
sigmoid(log_alpha - beta log(-gamma / zeta))`` (the paper prints ``log(gamma / zeta)``, whose
argument is negative; the minus sign is Louizos et al.'s) and its sum over the gates is the
expected L0 norm. At test time the gate is the deterministic
``clip(sigmoid(log_alpha) (zeta - gamma) + gamma, 0, 1)``.

The two can disagree: at ``log_alpha = -2.4`` the deterministic gate is exactly 0 while a sample
is nonzero with probability 0.31, so a law trained on the samples may control in training and
export as nothing (Fisher-KPP's gradient law did, docs/algorithms.md). ``settling`` closes the
gap: in training the gate is ``(1 - settling) z_sample + settling z_deterministic``, and a
schedule that ends at 1 trains the last steps on exactly the law that is exported.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import nn

__all__ = ["LOG_ALPHA_BOUNDS", "HardConcreteGate"]

# Louizos et al.'s reference code clamps log_alpha to [log 1e-2, log 1e2]. At these bounds the
# deterministic gate is exactly 0 or exactly 1 (its edges are at -+log(11) = -+2.40), while a
# training sample is still nonzero / below one with probability 0.047, so a gate can come back.
LOG_ALPHA_BOUNDS = (math.log(1e-2), math.log(1e2))

# torch.logit clamps the uniform samples to [eps, 1 - eps] so that the logistic noise is finite.
_EPS = 1e-6


class HardConcreteGate(nn.Module):
    """A tensor of independent hard-concrete gates, one per entry of ``shape``.

    In training mode ``forward()`` draws one sample of every gate (shared by the whole batch, as
    in Louizos et al.'s non-local variant); in eval mode it returns the deterministic gates.

    "Keep probability" here is ``P(z != 0)``, the expected L0 contribution of a gate. ``init_keep
    = 0.8`` therefore sets ``log_alpha = logit(0.8) + beta log(-gamma / zeta) = -0.212`` for the
    default constants, where the deterministic gate is 0.437 (Louizos et al.'s ``droprate_init``
    instead fixes ``sigmoid(log_alpha) = 1 - p``).

    ``log_alpha`` is projected onto ``log_alpha_bounds`` (in place, without gradient) every time
    the gate is used, as Louizos et al.'s ``constrain_parameters`` does after each step: projected
    gradient descent without a hook in the optimiser loop. Unlike a clamp inside the graph it
    keeps the gradient at a bound, so a gate pushed to a bound can come back. The parameter is
    never saved for backward, so the projection cannot invalidate a pending graph.

    Args:
        shape: Shape of the gate tensor, e.g. ``(n_features, n_outputs)``.
        init_keep: Initial ``P(z != 0)``, in ``(0, 1)`` and reachable inside the bounds.
        beta: Temperature of the concrete distribution, > 0.
        gamma: Lower stretch limit, < 0.
        zeta: Upper stretch limit, > 1.
        log_alpha_bounds: ``(lo, hi)`` of the effective ``log_alpha``.

    Attributes:
        log_alpha: Parameter of shape ``shape``, the gates' location.
    """

    def __init__(
        self,
        shape: int | Sequence[int],
        init_keep: float = 0.8,
        beta: float = 2 / 3,
        gamma: float = -0.1,
        zeta: float = 1.1,
        log_alpha_bounds: tuple[float, float] = LOG_ALPHA_BOUNDS,
    ) -> None:
        super().__init__()
        if not 0.0 < init_keep < 1.0:
            raise ValueError(f"init_keep must be in (0, 1), got {init_keep!r}")
        if not beta > 0:
            raise ValueError(f"beta must be > 0, got {beta!r}")
        if not gamma < 0:
            raise ValueError(f"gamma must be < 0, got {gamma!r}")
        if not zeta > 1:
            raise ValueError(f"zeta must be > 1, got {zeta!r}")
        lo, hi = (float(b) for b in log_alpha_bounds)
        if not lo < hi:
            raise ValueError(f"log_alpha_bounds must satisfy lo < hi, got {log_alpha_bounds!r}")
        self.beta, self.gamma, self.zeta = float(beta), float(gamma), float(zeta)
        self.log_alpha_bounds = (lo, hi)
        # log_alpha - shift is the logit of P(z != 0).
        self._shift = self.beta * math.log(-self.gamma / self.zeta)
        init = math.log(init_keep) - math.log1p(-init_keep) + self._shift
        if not lo <= init <= hi:
            keep = [1 / (1 + math.exp(self._shift - b)) for b in (lo, hi)]
            raise ValueError(
                f"init_keep must be in [{keep[0]:.3f}, {keep[1]:.3f}] for log_alpha_bounds "
                f"{self.log_alpha_bounds}, got {init_keep!r}"
            )
        self.init_keep = float(init_keep)
        self.log_alpha = nn.Parameter(torch.full(torch.Size(_as_shape(shape)), init))
        # Not saved: a schedule's state, which a run sets before every round (so a resumed run
        # continues it exactly), not the law's; a saved law trained on from a file starts at 0.
        # A float, not a buffer: reading it costs no device sync per forward.
        self.settling = 0.0

    def settle(self, fraction: float) -> None:
        """Set how far the training gates have moved to the deterministic ones: 0 samples
        them (Louizos et al.'s), 1 trains with the test-time gates.

        Raises:
            ValueError: ``fraction`` is not in ``[0, 1]``.
        """
        if not 0.0 <= fraction <= 1.0:
            raise ValueError(f"settling fraction must be in [0, 1], got {fraction!r}")
        self.settling = float(fraction)

    def projected_log_alpha(self) -> torch.Tensor:
        """``log_alpha`` after projecting it onto ``log_alpha_bounds`` (the parameter itself)."""
        with torch.no_grad():
            self.log_alpha.clamp_(*self.log_alpha_bounds)
        return self.log_alpha

    def keep_probability(self) -> torch.Tensor:
        """``P(z != 0)`` per gate, shape ``shape``."""
        return torch.sigmoid(self.projected_log_alpha() - self._shift)

    def expected_l0(self) -> torch.Tensor:
        """Expected number of nonzero gates, ``sum sigmoid(log_alpha - beta log(-gamma/zeta))``."""
        return self.keep_probability().sum()

    def _stretch_and_clip(self, s: torch.Tensor) -> torch.Tensor:
        return (s * (self.zeta - self.gamma) + self.gamma).clamp(0.0, 1.0)

    def sample(self) -> torch.Tensor:
        """One differentiable draw of every gate (reparameterised), shape ``shape``."""
        log_alpha = self.projected_log_alpha()
        # Logistic noise log u - log(1 - u), divided by beta here so that the graph has one add.
        noise = torch.rand_like(log_alpha).logit_(_EPS).div_(self.beta)
        t = torch.add(noise, log_alpha, alpha=1 / self.beta)
        return self._stretch_and_clip(torch.sigmoid(t))

    def deterministic(self) -> torch.Tensor:
        """The test-time gates ``clip(sigmoid(log_alpha)(zeta - gamma) + gamma, 0, 1)``."""
        return self._stretch_and_clip(torch.sigmoid(self.projected_log_alpha()))

    def zero_mask(self) -> torch.Tensor:
        """Bool tensor, ``True`` where the deterministic gate is exactly zero (term pruned)."""
        with torch.no_grad():
            return self.deterministic() == 0

    def forward(self) -> torch.Tensor:
        """Sampled gates in training mode (moved towards the deterministic ones by
        :meth:`settle`), deterministic gates in eval mode; shape ``shape``."""
        settling = self.settling
        if not self.training:
            return self.deterministic()
        if settling == 0.0:
            return self.sample()
        # The deterministic gate's value with the gradient of its unclipped line (straight
        # through the clip): a closed gate whose term would help still learns to open.
        line = torch.sigmoid(self.projected_log_alpha()) * (self.zeta - self.gamma) + self.gamma
        settled = line + (line.clamp(0.0, 1.0) - line).detach()
        return settled if settling == 1.0 else torch.lerp(self.sample(), settled, settling)

    def extra_repr(self) -> str:
        return (
            f"shape={tuple(self.log_alpha.shape)}, init_keep={self.init_keep}, "
            f"beta={self.beta:.4g}, gamma={self.gamma}, zeta={self.zeta}, "
            f"log_alpha_bounds={self.log_alpha_bounds}"
        )


def _as_shape(shape: int | Sequence[int]) -> tuple[int, ...]:
    dims = (shape,) if isinstance(shape, int) else tuple(shape)
    if any(isinstance(d, bool) or not isinstance(d, int) or d < 1 for d in dims):
        raise ValueError(f"shape must be positive integers, got {shape!r}")
    return dims
