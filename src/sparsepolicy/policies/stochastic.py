"""A Gaussian policy around any deterministic actor, for SAC and PPO.

The deterministic actor (a ``SparsePolynomialActor`` or an ``MLPActor``) stays the policy's
mean and its test-time action, so evaluation, equations and saving use the actor unchanged:
for the sparse actor the exported law is the same ``a = tanh(Theta(s) (Xi . Z))`` as under TD3.
"""

from __future__ import annotations

import math

import torch
from torch import nn

__all__ = ["GaussianPolicy"]


class GaussianPolicy(nn.Module):
    """``actor`` plus a learned, state-independent log-std per action.

    ``squash=True`` (SAC, Haarnoja et al. 2018): ``u ~ N(actor.preactivation(s), std^2)`` and
    ``a = action_scale * tanh(u)``, with the change-of-variables log-density.
    ``squash=False`` (PPO, Schulman et al. 2017): ``a ~ N(actor(s), std^2)``, the mean being the
    actor's bounded output; the environment gets ``clip(a, -1, 1)``.

    Args:
        actor: Deterministic actor with ``preactivation`` (``squash=True``), ``forward``,
            ``regularization_loss`` and an ``act_dim`` attribute.
        squash: See above.
        init_log_std: Initial log-std of every action dimension.
        log_std_bounds: The log-std is clamped to this range where it is used.
    """

    def __init__(
        self,
        actor: nn.Module,
        squash: bool,
        init_log_std: float = 0.0,
        log_std_bounds: tuple[float, float] = (-5.0, 2.0),
    ) -> None:
        super().__init__()
        if not log_std_bounds[0] <= init_log_std <= log_std_bounds[1]:
            raise ValueError(f"init_log_std must lie in {log_std_bounds}; got {init_log_std}")
        self.actor, self.squash = actor, bool(squash)
        self.log_std_bounds = log_std_bounds
        self.log_std = nn.Parameter(torch.full((actor.act_dim,), float(init_log_std)))
        self.action_scale = float(getattr(actor, "action_scale", 1.0))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """The deterministic (test-time) action, ``(..., act_dim)``: the actor's."""
        return self.actor(obs)

    def regularization_loss(self) -> torch.Tensor:
        """The actor's penalty (the log-std is not regularised)."""
        return self.actor.regularization_loss()

    def std(self) -> torch.Tensor:
        """``(act_dim,)`` standard deviations."""
        return self.log_std.clamp(*self.log_std_bounds).exp()

    def mean(self, obs: torch.Tensor) -> torch.Tensor:
        """``(..., act_dim)``: the Gaussian's mean (pre-``tanh`` when squashing)."""
        return self.actor.preactivation(obs) if self.squash else self.actor(obs)

    def sample(
        self, obs: torch.Tensor, generator: torch.Generator | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """A reparameterised sample and its log-density.

        Returns:
            ``action (..., act_dim)`` and ``log_prob (...)``.
        """
        mean, std = self.mean(obs), self.std()
        eps = torch.randn(mean.shape, generator=generator, dtype=mean.dtype, device=mean.device)
        u = mean + std * eps
        log_prob = _normal_log_prob(eps, std).sum(-1)
        if not self.squash:
            return u, log_prob
        # log|d tanh(u)/du| = 2 (log 2 - u - softplus(-2u)), stable for large |u|
        log_det = 2.0 * (math.log(2.0) - u - nn.functional.softplus(-2.0 * u))
        log_prob = log_prob - (log_det + math.log(self.action_scale)).sum(-1)
        return self.action_scale * torch.tanh(u), log_prob

    def log_prob(
        self, obs: torch.Tensor, action: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Log-density and entropy of given (unsquashed) actions, both ``(...)``; PPO only."""
        if self.squash:
            raise ValueError("log_prob of given actions is defined for squash=False only")
        std = self.std()
        log_prob = _normal_log_prob((action - self.mean(obs)) / std, std).sum(-1)
        entropy = (0.5 * math.log(2 * math.pi * math.e) + std.log()).sum().expand_as(log_prob)
        return log_prob, entropy


def _normal_log_prob(z: torch.Tensor, std: torch.Tensor) -> torch.Tensor:
    """Elementwise log N(x; m, std^2) written in the standardised ``z = (x - m) / std``."""
    return -0.5 * z.square() - std.log() - 0.5 * math.log(2 * math.pi)
