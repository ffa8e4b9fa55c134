"""TD3 (Fujimoto et al. 2018) with the actor as a plug, and DDPG as TD3 without its tricks.

The actor is any ``nn.Module`` with ``forward(obs) -> action in [-1, 1]`` and
``regularization_loss() -> scalar``; the update adds that loss at ONE named seam and knows
nothing else about the actor (the paper's claim that its sparse policy needs no change to the
policy-optimisation procedure, made literal).

DDPG (Lillicrap et al. 2015) is the same update with one critic, no target-policy smoothing and
no policy delay (``DDPGConfig``), which is how Fujimoto et al. derive TD3 from it.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import torch
from torch import nn

from sparsepolicy._fields import check_fields, option
from sparsepolicy._hardware import PRECISIONS, resolve_precision
from sparsepolicy.agents.base import WIDTHS, Agent, valid_widths
from sparsepolicy.agents.buffer import Transitions
from sparsepolicy.agents.critics import (
    CRITICS,
    LocalQ,
    StackedQ,
    critic_step,
    fit_normalizers,
    polyak,
)

__all__ = ["DDPG", "TD3", "DDPGConfig", "TD3Config"]


@dataclass(frozen=True)
class TD3Config:
    """TD3 hyperparameters (paper table 3; docs/algorithms.md)."""

    section: ClassVar[str] = "td3"

    gamma: float = option(0.99, "Discount factor of the return the critics estimate.")
    tau: float = option(
        0.005,
        "Fraction by which the target networks move towards the trained ones per actor update.",
    )
    actor_lr: float = option(3e-4, "Adam learning rate of the actor.")
    critic_lr: float = option(3e-4, "Adam learning rate of the critics.")
    batch_size: int = option(256, "Transitions sampled from the replay buffer per gradient step.")
    policy_delay: int = option(2, "Critic updates per actor (and target) update.")
    target_noise: float = option(
        0.2, "Std of the noise on the target policy's action (target-policy smoothing)."
    )
    target_noise_clip: float = option(0.5, "Clip of the target-policy smoothing noise.")
    exploration_noise: float = option(
        0.1, "Std of the Gaussian noise on the actor's action in [-1, 1] while collecting."
    )
    critic_hidden: tuple[int, ...] = option((256, 256), "Hidden layer widths of each Q network.")
    actor_hidden: tuple[int, ...] = option(
        (256, 256), "Hidden layer widths of the DNN actor (sparse laws ignore it)."
    )
    n_critics: int = option(2, "Q networks; the target takes their minimum (2: clipped double Q).")
    critic: str = option(
        "global",
        'What each Q network reads: "global" (the whole observation and action) or "local" '
        "(one network shared by the actuators, on each one's nearest sensors).",
    )
    """The paper's critic is "global". A "local" one, shared by the actuators, reads actuator
    i's ``critic_window`` nearest sensors, its local parameters and its action, Q being the mean
    over the actuators (``LocalQ``; docs/shared-laws.md, "A critic that transfers"). A local
    critic's weights do not depend on the domain's size, so a warm start copies it from another
    size. It was measured with ``critic_hidden = (64, 64)``: it reads batch x actuators rows,
    and at 256-256 a step on KS at 64 actuators costs 12x as much."""
    critic_window: int = option(
        5, 'Sensors each actuator\'s local critic reads, the nearest ones (critic "local").'
    )
    critic_weight_decay: float = option(0.0, "L2 weight decay of the critics' Adam.")
    critic_precision: str = option(
        "float32",
        'Matmul precision of the critics\' hidden layers: "float32", "bfloat16" or "auto" (bf16 '
        "where the CPU has AMX).",
    )
    """bf16: bf16 products and activations; fp32 weights, gradients, optimiser state, Q outputs,
    targets and losses. "auto" decides by ``sparsepolicy._hardware``. The default is fp32
    everywhere: on 4 KS seeds bf16 critics learned more slowly (docs/speed.md, "Precision")."""
    actor_precision: str = option(
        "float32", "Matmul precision of the DNN actor's hidden layers (as critic_precision)."
    )
    """Its output layer is fp32. Polynomial actors always compute in fp32: their product is
    small and their coefficients are the law."""
    normalize: bool = option(
        False, "Standardise observations and scale rewards by 1/std, fitted on the warm-up data."
    )
    """The critics' observations (and the actor's, if it has an ``InputNormalizer``) are
    standardised and rewards scaled by 1/std, all fitted once on the warm-up data
    (``fit_normalization``) and then frozen."""
    max_grad_norm: float = option(
        0.0, "Clip the global gradient norm of the critics and of the actor to this (0: none)."
    )

    def __post_init__(self) -> None:
        check_fields(
            self,
            f"{self.section}.",
            {
                "gamma": (lambda v: 0 <= v <= 1, "in [0, 1]"),
                "tau": (lambda v: 0 < v <= 1, "in (0, 1]"),
                "actor_lr": (lambda v: v > 0, "> 0"),
                "critic_lr": (lambda v: v > 0, "> 0"),
                "batch_size": (lambda v: v >= 1, ">= 1"),
                "policy_delay": (lambda v: v >= 1, ">= 1"),
                "target_noise": (lambda v: v >= 0, ">= 0"),
                "target_noise_clip": (lambda v: v >= 0, ">= 0"),
                "exploration_noise": (lambda v: v >= 0, ">= 0"),
                "critic_hidden": (valid_widths, WIDTHS),
                "actor_hidden": (valid_widths, WIDTHS),
                "n_critics": (lambda v: 1 <= v <= 16, "in [1, 16]"),
                "critic": (lambda v: v in CRITICS, f"one of {list(CRITICS)}"),
                "critic_window": (lambda v: v >= 1, ">= 1"),
                "critic_weight_decay": (lambda v: v >= 0, ">= 0"),
                "critic_precision": (lambda v: v in PRECISIONS, f"one of {list(PRECISIONS)}"),
                "actor_precision": (lambda v: v in PRECISIONS, f"one of {list(PRECISIONS)}"),
                "max_grad_norm": (lambda v: v >= 0, ">= 0"),
            },
        )


def _ddpg(name: str, default: Any) -> Any:
    """The field ``name`` of ``TD3Config`` (its help) with DDPG's ``default``."""
    return option(default, TD3Config.__dataclass_fields__[name].metadata["help"])


@dataclass(frozen=True)
class DDPGConfig(TD3Config):
    """DDPG hyperparameters (Lillicrap et al. 2015, section 7): Adam 1e-4 (actor) and 1e-3
    (critic), L2 weight decay 1e-2 on the critic, tau 1e-3, batch 64, 400-300 hidden units, one
    critic, no target smoothing, no policy delay. Exploration is Gaussian N(0, 0.1) as in
    Fujimoto et al.'s DDPG baseline rather than the original Ornstein-Uhlenbeck process."""

    section: ClassVar[str] = "ddpg"
    tau: float = _ddpg("tau", 1e-3)
    actor_lr: float = _ddpg("actor_lr", 1e-4)
    critic_lr: float = _ddpg("critic_lr", 1e-3)
    batch_size: int = _ddpg("batch_size", 64)
    policy_delay: int = _ddpg("policy_delay", 1)
    target_noise: float = _ddpg("target_noise", 0.0)
    critic_hidden: tuple[int, ...] = _ddpg("critic_hidden", (400, 300))
    actor_hidden: tuple[int, ...] = _ddpg("actor_hidden", (400, 300))
    n_critics: int = _ddpg("n_critics", 1)
    critic_weight_decay: float = _ddpg("critic_weight_decay", 1e-2)


class TD3(Agent):
    """Twin-delayed DDPG around a pluggable actor.

    Args:
        actor: Module mapping ``(B, obs_dim)`` observations to ``(B, act_dim)`` actions in
            ``[-1, 1]``, with ``regularization_loss()``.
        obs_dim: Observation size the agent sees (after ``observation_indices``).
        act_dim: Action size.
        config: Hyperparameters.
        seed: Seeds the critic initialisation and the update noise.
        observation_indices: If given, actor and critic see only these observation entries
            (``td3-no-param``: the sensors, not ``mu``).
        time_feature: The critics also see the time-to-go column (``Agent``).
        critic_inputs: With ``config.critic = "local"``: ``(obs_dim, act_dim * n_local)``,
            each actuator's local critic inputs from the agent's view of the observation
            (``LocalQ``); ignored otherwise.
    """

    checkpointed_modules = ("actor", "actor_target", "critic", "critic_target")
    checkpointed_optimizers = ("actor_optimizer", "critic_optimizer")
    checkpointed_numbers = ("updates", "reward_scale", "normalization_fitted")

    def __init__(
        self,
        actor: nn.Module,
        obs_dim: int,
        act_dim: int,
        config: TD3Config,
        seed: int = 0,
        observation_indices: Sequence[int] | None = None,
        time_feature: bool = False,
        critic_inputs: np.ndarray | None = None,
    ):
        super().__init__(actor, obs_dim, act_dim, config, seed, observation_indices, time_feature)
        networks = {
            "hidden": config.critic_hidden,
            "precision": resolve_precision(config.critic_precision),
            "normalize_inputs": config.normalize,
            "n_critics": config.n_critics,
        }
        if config.critic == "local":
            if critic_inputs is None:
                raise ValueError('critic "local" needs critic_inputs (the local layout)')
            self.critic = self.seeded(
                lambda: LocalQ(critic_inputs, act_dim, int(self.time_feature), **networks)
            )
        else:
            self.critic = self.seeded(lambda: StackedQ(self.critic_obs_dim, act_dim, **networks))
        self.actor_target = copy.deepcopy(actor).eval()
        self.critic_target = copy.deepcopy(self.critic)
        for p in (*self.actor_target.parameters(), *self.critic_target.parameters()):
            p.requires_grad_(False)
        # fused Adam: one kernel per step instead of a Python loop over parameters
        self._actor_params = list(actor.parameters())
        self.actor_optimizer = torch.optim.Adam(self._actor_params, lr=config.actor_lr, fused=True)
        self.critic_optimizer = torch.optim.Adam(
            self.critic.parameters(),
            lr=config.critic_lr,
            weight_decay=config.critic_weight_decay,
            fused=True,
        )
        self.reward_scale = 1.0
        self.normalization_fitted = False

    def fit_normalization(self, obs: np.ndarray, reward: np.ndarray) -> None:
        """Fit every ``InputNormalizer`` of the actor and critics (targets included) to the
        observations, and set the reward scale to ``1 / std(reward)``; once, on warm-up data.

        Args:
            obs: ``(N, env_obs_dim)`` observations, ``N >= 1``.
            reward: ``(N,)`` rewards.
        """
        obs = self.tensor(np.asarray(obs))
        fit_normalizers((self.actor, self.actor_target), self.view(obs))
        fit_normalizers((self.critic, self.critic_target), self.critic_view(obs))
        self.reward_scale = 1.0 / max(float(np.std(reward)), 1e-8)
        self.normalization_fitted = True

    @torch.no_grad()
    def explore_action(self, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """The deterministic action plus Gaussian noise of std ``exploration_noise``."""
        action = self.act(obs)
        return action + rng.normal(0.0, self.config.exploration_noise, action.shape)

    @torch.no_grad()
    def target_values(self, batch: Transitions) -> torch.Tensor:
        """TD targets ``c r + gamma (1 - terminated) min_i Q_i'(s', pi'(s') + clip(eps))``, (B,),
        with ``c = reward_scale`` (1 unless normalised)."""
        cfg = self.config
        shape = batch.action.shape
        noise = torch.randn(shape, generator=self.generator, device=self.device) * cfg.target_noise
        noise = noise.clamp(-cfg.target_noise_clip, cfg.target_noise_clip)
        next_action = (self.actor_target(self.view(batch.next_obs)) + noise).clamp(-1.0, 1.0)
        next_q = self.critic_target(self.critic_view(batch.next_obs), next_action)
        next_q = next_q.min(dim=0).values
        reward = batch.reward * self.reward_scale
        return reward + cfg.gamma * (1.0 - batch.terminated) * next_q

    def update(self, batch: Transitions) -> dict[str, float]:
        """One TD3 gradient step on a batch.

        Returns:
            ``critic_loss``, the diagnostics ``q_mean`` and ``target_mean`` (the critics' mean
            Q on the batch and the mean TD target), and, on actor steps, ``actor_loss`` and
            ``regularization``.
        """
        cfg = self.config
        obs, critic_obs = self.view(batch.obs), self.critic_view(batch.obs)

        # Targets: smoothed target policy, clipped double Q, no bootstrap after a termination.
        target = self.target_values(batch)

        # Critic loss: every Q network regresses on the same target.
        critic_loss, q_mean = critic_step(
            self.critic, self.critic_optimizer, critic_obs, batch.action, target, cfg.max_grad_norm
        )
        self.updates += 1
        metrics = {
            "critic_loss": critic_loss,
            "q_mean": q_mean,
            "target_mean": target.mean().item(),
        }

        # Delayed actor update, then Polyak averaging of both targets.
        if self.updates % cfg.policy_delay == 0:
            q_actor = self.critic.q1(critic_obs, self.actor(obs))
            # The single seam: the actor's own regulariser (L0 / L1 penalty, or zero).
            regularization = self.actor.regularization_loss()
            actor_loss = -q_actor.mean() + regularization
            # Gradients for the actor only: the critic's weight gradients are not needed here.
            grads = torch.autograd.grad(actor_loss, self._actor_params, allow_unused=True)
            for p, g in zip(self._actor_params, grads, strict=True):
                p.grad = g
            if cfg.max_grad_norm:
                nn.utils.clip_grad_norm_(self._actor_params, cfg.max_grad_norm)
            self.actor_optimizer.step()
            polyak(self.actor, self.actor_target, cfg.tau)
            polyak(self.critic, self.critic_target, cfg.tau)
            metrics["actor_loss"] = actor_loss.item()
            metrics["regularization"] = float(regularization.detach())
        return metrics


class DDPG(TD3):
    """DDPG: ``TD3`` run with a ``DDPGConfig`` (one critic, no smoothing, no delay)."""

    def __init__(self, actor: nn.Module, obs_dim: int, act_dim: int, config: DDPGConfig, **kw):
        if not isinstance(config, DDPGConfig):
            raise ValueError("DDPG needs a DDPGConfig")
        super().__init__(actor, obs_dim, act_dim, config, **kw)
