"""SAC (Haarnoja et al. 2018, with automatic entropy tuning) around a pluggable actor.

The deterministic actor becomes the mean of a tanh-squashed Gaussian with a learned,
state-independent log-std (``policies.GaussianPolicy``); its regulariser enters the actor loss
at the same single seam as in TD3. The test-time policy is the actor itself, ``tanh`` of the
mean, so a sparse polynomial actor exports the same law as under TD3.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import torch
from torch import nn

from sparsepolicy._fields import check_fields, option
from sparsepolicy.agents.base import WIDTHS, Agent, valid_widths
from sparsepolicy.agents.buffer import Transitions
from sparsepolicy.agents.critics import StackedQ, critic_step, polyak
from sparsepolicy.policies.stochastic import GaussianPolicy

__all__ = ["SAC", "SACConfig"]


@dataclass(frozen=True)
class SACConfig:
    """SAC hyperparameters (Haarnoja et al. 2018, "SAC: algorithms and applications", table 1)."""

    section: ClassVar[str] = "sac"

    gamma: float = option(0.99, "Discount factor of the soft return the critics estimate.")
    tau: float = option(
        0.005, "Fraction by which the target critics move towards the critics per update."
    )
    actor_lr: float = option(3e-4, "Adam learning rate of the actor and its log-std.")
    critic_lr: float = option(3e-4, "Adam learning rate of the critics.")
    alpha_lr: float = option(3e-4, "Adam learning rate of the entropy temperature.")
    batch_size: int = option(256, "Transitions sampled from the replay buffer per gradient step.")
    critic_hidden: tuple[int, ...] = option(
        (256, 256), "Hidden layer widths of each of the two Q networks."
    )
    actor_hidden: tuple[int, ...] = option(
        (256, 256),
        "Hidden layer widths of the DNN actor, the Gaussian's mean (sparse laws ignore it).",
    )
    initial_alpha: float = option(1.0, "Entropy temperature at the start (then learned).")
    target_entropy: float | None = option(
        None, "Entropy the temperature update keeps the policy near (None: -act_dim)."
    )
    init_log_std: float = option(
        0.0, "Initial log-std of the Gaussian around the actor (state-independent, learned)."
    )

    def __post_init__(self) -> None:
        check_fields(
            self,
            "sac.",
            {
                "gamma": (lambda v: 0 <= v <= 1, "in [0, 1]"),
                "tau": (lambda v: 0 < v <= 1, "in (0, 1]"),
                "actor_lr": (lambda v: v > 0, "> 0"),
                "critic_lr": (lambda v: v > 0, "> 0"),
                "alpha_lr": (lambda v: v > 0, "> 0"),
                "batch_size": (lambda v: v >= 1, ">= 1"),
                "critic_hidden": (valid_widths, WIDTHS),
                "actor_hidden": (valid_widths, WIDTHS),
                "initial_alpha": (lambda v: v > 0, "> 0"),
                "init_log_std": (lambda v: -5 <= v <= 2, "in [-5, 2]"),
            },
        )


class SAC(Agent):
    """Soft actor-critic with twin critics and a learned temperature.

    Args:
        actor: Deterministic actor (``preactivation``, ``forward``, ``regularization_loss``,
            ``act_dim``); it becomes the Gaussian's mean.
        obs_dim: Observation size the agent sees.
        act_dim: Action size.
        config: Hyperparameters.
        seed: Seeds the critic initialisation and the update noise.
        observation_indices: If given, actor and critic see only these observation entries.
        time_feature: The critics also see the time-to-go column (``Agent``).
    """

    checkpointed_modules = ("policy", "critic", "critic_target")
    checkpointed_optimizers = ("actor_optimizer", "critic_optimizer", "alpha_optimizer")
    checkpointed_tensors = ("log_alpha",)

    def __init__(
        self,
        actor: nn.Module,
        obs_dim: int,
        act_dim: int,
        config: SACConfig,
        seed: int = 0,
        observation_indices: Sequence[int] | None = None,
        time_feature: bool = False,
    ):
        super().__init__(actor, obs_dim, act_dim, config, seed, observation_indices, time_feature)
        self.critic = self.seeded(
            lambda: StackedQ(self.critic_obs_dim, act_dim, config.critic_hidden)
        )
        self.policy = GaussianPolicy(actor, squash=True, init_log_std=config.init_log_std)
        self.critic_target = copy.deepcopy(self.critic)
        for p in self.critic_target.parameters():
            p.requires_grad_(False)
        self.log_alpha = torch.tensor(math.log(config.initial_alpha), requires_grad=True)
        self.target_entropy = (
            -float(act_dim) if config.target_entropy is None else config.target_entropy
        )
        self._policy_params = list(self.policy.parameters())
        self.actor_optimizer = torch.optim.Adam(self._policy_params, lr=config.actor_lr)
        self.critic_optimizer = torch.optim.Adam(self.critic.parameters(), lr=config.critic_lr)
        self.alpha_optimizer = torch.optim.Adam([self.log_alpha], lr=config.alpha_lr)

    @torch.no_grad()
    def explore_action(self, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """A sample ``tanh(mean + std * eps)`` of the squashed Gaussian (deterministic gates)."""
        x = self.view(self.tensor(obs))
        with self.test_mode():
            mean = self.policy.mean(x).cpu().numpy()
        eps = rng.normal(0.0, 1.0, mean.shape)
        return np.tanh(mean + self.policy.std().cpu().numpy() * eps)

    @property
    def alpha(self) -> float:
        return float(self.log_alpha.detach().exp())

    @torch.no_grad()
    def target_values(self, batch: Transitions) -> torch.Tensor:
        """``r + gamma (1 - terminated) (min_i Q_i'(s', a') - alpha log pi(a'|s'))``, (B,)."""
        next_action, next_log_prob = self.policy.sample(self.view(batch.next_obs), self.generator)
        next_q = self.critic_target(self.critic_view(batch.next_obs), next_action)
        next_q = next_q.min(dim=0).values
        soft_q = next_q - self.log_alpha.exp() * next_log_prob
        return batch.reward + self.config.gamma * (1.0 - batch.terminated) * soft_q

    def update(self, batch: Transitions) -> dict[str, float]:
        """One SAC step: critics, actor (with the actor's regulariser), temperature, targets."""
        cfg = self.config
        obs, critic_obs = self.view(batch.obs), self.critic_view(batch.obs)

        # Targets: soft value of the next state under the current policy.
        target = self.target_values(batch)

        # Critic loss: both Q networks regress on the same target.
        critic_loss, q_mean = critic_step(
            self.critic, self.critic_optimizer, critic_obs, batch.action, target
        )

        # Actor loss: maximise soft Q under reparameterised samples.
        action, log_prob = self.policy.sample(obs, self.generator)
        q = self.critic(critic_obs, action).min(dim=0).values
        alpha = self.log_alpha.exp().detach()
        # The single seam: the actor's own regulariser (L0 / L1 penalty, or zero).
        regularization = self.policy.regularization_loss()
        actor_loss = (alpha * log_prob - q).mean() + regularization
        grads = torch.autograd.grad(actor_loss, self._policy_params, allow_unused=True)
        for p, g in zip(self._policy_params, grads, strict=True):
            p.grad = g
        self.actor_optimizer.step()

        # Temperature: keep the policy's entropy near the target.
        alpha_loss = -(self.log_alpha * (log_prob.detach() + self.target_entropy)).mean()
        self.alpha_optimizer.zero_grad(set_to_none=True)
        alpha_loss.backward()
        self.alpha_optimizer.step()

        polyak(self.critic, self.critic_target, cfg.tau)
        self.updates += 1
        return {
            "critic_loss": critic_loss,
            "q_mean": q_mean,
            "target_mean": target.mean().item(),
            "actor_loss": actor_loss.item(),
            "regularization": float(regularization.detach()),
            "alpha": self.alpha,
            "entropy": float(-log_prob.detach().mean()),
        }
