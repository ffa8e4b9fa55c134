"""Analytic policy gradients through the solver: no critic, the gradient of the return itself.

The solver is a differentiable torch program
(:class:`~sparsepolicy.envs.differentiable.DifferentiableControl`), so the return of a batch of
episodes is a differentiable function of the law's weights, through every action and every
sub-step (Holl, Koltun and Thuerey, ICLR 2020; the short-horizon form of Xu et al.'s SHAC,
ICLR 2022, without its critic). A chaotic PDE's gradients grow over long horizons, so each
episode is cut into windows of ``window`` control steps: the agent takes one Adam step on the
window's mean reward per step (averaged over the batch), and the state passes to the next
window detached (truncated backpropagation through time). The actor's regulariser enters at
the same seam as in TD3, so the L0 gates learn as they do there.

The rollout itself is the collection's
(:class:`~sparsepolicy.experiments.collect.GradientCollection`): the agent sees a
differentiable scalar and knows nothing of the PDE.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar

import torch
from torch import nn

from sparsepolicy._fields import check_fields, option
from sparsepolicy.agents.base import Agent

__all__ = ["APG", "APGConfig"]


@dataclass(frozen=True)
class APGConfig:
    """Analytic-policy-gradient hyperparameters (measured on KS and CDR: docs/algorithms.md)."""

    section: ClassVar[str] = "apg"

    lr: float = option(0.1, "Adam learning rate of the actor.")
    window: int = option(
        10, "Control steps per gradient step: how far back the gradient flows through the solver."
    )
    """The truncation of backpropagation through time: the state passes to the next window
    detached."""
    horizon: int | None = option(
        None, "Control steps of each training episode, at most max_episode_steps (None: those)."
    )
    """The evaluation always runs the protocol's episodes."""
    max_grad_norm: float = option(1.0, "Clip the actor's gradient norm to this (0: no clipping).")
    """A step whose gradient is not finite (a blown-up row in the window) is skipped."""

    def __post_init__(self) -> None:
        check_fields(
            self,
            f"{self.section}.",
            {
                "lr": (lambda v: v > 0, "> 0"),
                "window": (lambda v: 1 <= v <= 10_000, "in [1, 10000]"),
                "horizon": (lambda v: v is None or 1 <= v <= 10**6, "None or >= 1"),
                "max_grad_norm": (lambda v: v >= 0, ">= 0"),
            },
        )


class APG(Agent):
    """Gradient ascent on the windowed return of a differentiable rollout.

    Args:
        actor: Any differentiable actor with ``regularization_loss()`` (the registry builds
            the sparse laws: ``l0-poly-apg``, ``l0-local-apg``, ...).
        obs_dim: Observation size the agent sees.
        act_dim: Action size.
        config: Hyperparameters.
        seed: Seeds the update-noise generator (APG itself draws nothing).
        observation_indices: If given, the law sees only these observation entries.
        time_feature: Accepted for the agent contract; APG has no critic to show it to.
    """

    collection = "gradient"
    trains_mlp = False
    checkpointed_optimizers = ("optimizer",)

    def __init__(
        self,
        actor: nn.Module,
        obs_dim: int,
        act_dim: int,
        config: APGConfig,
        seed: int = 0,
        observation_indices: Sequence[int] | None = None,
        time_feature: bool = False,
    ):
        super().__init__(actor, obs_dim, act_dim, config, seed, observation_indices, time_feature)
        self._params = list(actor.parameters())
        self.optimizer = torch.optim.Adam(self._params, lr=config.lr)

    def policy(self, obs: torch.Tensor) -> torch.Tensor:
        """The actor's actions ``(B, act_dim)`` of observations ``(B, obs_dim)`` (any float
        dtype), differentiable: what the rollout steps with."""
        return self.actor(self.view(obs.to(device=self.device, dtype=torch.float32)))

    def update(self, window_reward: torch.Tensor) -> dict[str, float]:
        """One gradient step ascending ``window_reward``: a differentiable scalar, the mean
        reward per step and episode of the window just rolled out.

        Returns:
            ``actor_loss`` (``-window_reward`` plus the regulariser), ``regularization``, the
            gradient norm before clipping and ``skipped`` (1 if it was not finite).
        """
        cfg = self.config
        # The single seam: the actor's own regulariser (L0 / L1 penalty), as in TD3.
        regularization = self.actor.regularization_loss()
        loss = -window_reward + regularization
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        norm = nn.utils.clip_grad_norm_(self._params, cfg.max_grad_norm or math.inf)
        finite = bool(torch.isfinite(norm))
        if finite:
            self.optimizer.step()
        self.updates += 1
        return {
            "actor_loss": float(loss.detach()),
            "regularization": float(regularization.detach()),
            "grad_norm": float(norm) if finite else math.inf,
            "skipped": float(not finite),
        }
