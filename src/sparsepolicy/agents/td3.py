"""TD3 (Fujimoto et al. 2018) with the actor as a plug.

The actor is any ``nn.Module`` with ``forward(obs) -> action in [-1, 1]`` and
``regularization_loss() -> scalar``; the update adds that loss at ONE named seam and knows
nothing else about the actor (the paper's claim that its sparse policy needs no change to the
policy-optimisation procedure, made literal).
"""

from __future__ import annotations

import copy
import itertools
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn

from sparsepolicy.agents.buffer import Transitions
from sparsepolicy.policies import InputNormalizer

__all__ = ["TD3", "TD3Config", "TwinQ"]


@dataclass(frozen=True)
class TD3Config:
    """TD3 hyperparameters (paper table 3, SPEC section 6)."""

    gamma: float = 0.99
    """Discount factor."""
    tau: float = 0.005
    """Polyak factor of the target networks."""
    actor_lr: float = 3e-4
    """Adam learning rate of the actor."""
    critic_lr: float = 3e-4
    """Adam learning rate of the critics."""
    batch_size: int = 256
    """Mini-batch size."""
    policy_delay: int = 2
    """Critic updates per actor (and target) update."""
    target_noise: float = 0.2
    """Std of the target-policy smoothing noise."""
    target_noise_clip: float = 0.5
    """Clip of the target-policy smoothing noise."""
    exploration_noise: float = 0.1
    """Std of the Gaussian exploration noise on the normalised action."""
    critic_hidden: tuple[int, ...] = (256, 256)
    """Hidden layer sizes of each Q network."""
    critic_precision: str = "float32"
    """Matmul precision of the critics: "float32", or "bfloat16" (fp32 weights and
    accumulation, bf16 products: on CPUs with AMX several times faster)."""
    normalize: bool = False
    """Standardise the critics' observations (and the actor's, if it has an
    ``InputNormalizer``) and scale rewards by 1/std, all fitted once on the warm-up data
    (``fit_normalization``) and then frozen."""
    max_grad_norm: float = 0.0
    """Clip the global gradient norm of the critics and of the actor to this (0: no clipping)."""

    def __post_init__(self) -> None:
        checks = {
            "gamma": 0 <= self.gamma <= 1,
            "tau": 0 < self.tau <= 1,
            "actor_lr": self.actor_lr > 0,
            "critic_lr": self.critic_lr > 0,
            "batch_size": self.batch_size >= 1,
            "policy_delay": self.policy_delay >= 1,
            "target_noise": self.target_noise >= 0,
            "target_noise_clip": self.target_noise_clip >= 0,
            "exploration_noise": self.exploration_noise >= 0,
            "critic_hidden": len(self.critic_hidden) >= 1 and min(self.critic_hidden) >= 1,
            "critic_precision": self.critic_precision in ("float32", "bfloat16"),
            "max_grad_norm": self.max_grad_norm >= 0,
        }
        ranges = {
            "gamma": "[0, 1]",
            "tau": "(0, 1]",
            "batch_size": ">= 1",
            "policy_delay": ">= 1",
            "critic_hidden": "non-empty, sizes >= 1",
            "critic_precision": "'float32' or 'bfloat16'",
        }
        for name, ok in checks.items():
            if not ok:
                allowed = ranges.get(name, "> 0" if name.endswith("lr") else ">= 0")
                raise ValueError(f"td3.{name} must be {allowed}; got {getattr(self, name)!r}")


class TwinQ(nn.Module):
    """Two Q networks ``Q_i(s, a)`` evaluated as one batched computation.

    The weights of both networks are stacked (``(2, in, out)``) so a forward pass is one
    ``baddbmm`` per layer instead of two separate MLPs. Initialised like ``nn.Linear``.

    Args:
        obs_dim: Observation size.
        act_dim: Action size.
        hidden: Hidden layer sizes.
        precision: ``"float32"`` or ``"bfloat16"``: the products of the layer matmuls are
            taken in bf16 (weights stay fp32 and receive fp32 gradients).
        normalize_inputs: Standardise the observation part of the input with a frozen
            ``InputNormalizer`` (identity until fitted).
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        hidden: Sequence[int] = (256, 256),
        precision: str = "float32",
        normalize_inputs: bool = False,
    ):
        super().__init__()
        self.obs_normalizer = InputNormalizer(obs_dim) if normalize_inputs else nn.Identity()
        self.compute_dtype = {"float32": torch.float32, "bfloat16": torch.bfloat16}[precision]
        dims = [obs_dim + act_dim, *hidden, 1]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for fan_in, fan_out in itertools.pairwise(dims):
            bound = 1.0 / math.sqrt(fan_in)
            self.weights.append(
                nn.Parameter(torch.empty(2, fan_in, fan_out).uniform_(-bound, bound))
            )
            self.biases.append(nn.Parameter(torch.empty(2, 1, fan_out).uniform_(-bound, bound)))

    def _mlp(self, x: torch.Tensor, n: int) -> torch.Tensor:
        last = len(self.weights) - 1
        dtype = self.compute_dtype
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            if dtype == torch.float32:
                x = torch.baddbmm(b[:n], x, w[:n])
            else:
                x = torch.bmm(x.to(dtype), w[:n].to(dtype)).float() + b[:n]
            if i < last:
                x = torch.relu(x)
        return x.squeeze(-1)

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Both Q values, ``(2, B)``."""
        x = torch.cat([self.obs_normalizer(obs), action], dim=-1)
        return self._mlp(x.unsqueeze(0).expand(2, -1, -1), 2)

    def q1(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """The first Q network only (the actor's objective), ``(B,)``."""
        x = torch.cat([self.obs_normalizer(obs), action], dim=-1)
        return self._mlp(x.unsqueeze(0), 1)[0]


class TD3:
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
    """

    def __init__(
        self,
        actor: nn.Module,
        obs_dim: int,
        act_dim: int,
        config: TD3Config,
        seed: int = 0,
        observation_indices: Sequence[int] | None = None,
    ):
        self.config = config
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.observation_indices = (
            None if observation_indices is None else torch.as_tensor(list(observation_indices))
        )
        self.generator = torch.Generator().manual_seed(seed)
        with torch.random.fork_rng():
            torch.manual_seed(seed)
            self.critic = TwinQ(
                obs_dim, act_dim, config.critic_hidden, config.critic_precision, config.normalize
            )
        self.actor = actor
        self.actor_target = copy.deepcopy(actor).eval()
        self.critic_target = copy.deepcopy(self.critic)
        for p in (*self.actor_target.parameters(), *self.critic_target.parameters()):
            p.requires_grad_(False)
        # fused Adam: one kernel per step instead of a Python loop over parameters
        self._actor_params = list(actor.parameters())
        self.actor_optimizer = torch.optim.Adam(self._actor_params, lr=config.actor_lr, fused=True)
        self.critic_optimizer = torch.optim.Adam(
            self.critic.parameters(), lr=config.critic_lr, fused=True
        )
        self.updates = 0
        self.reward_scale = 1.0
        self.normalization_fitted = False

    def fit_normalization(self, obs: np.ndarray, reward: np.ndarray) -> None:
        """Fit every ``InputNormalizer`` of the actor and critics (targets included) to the
        observations, and set the reward scale to ``1 / std(reward)``; once, on warm-up data.

        Args:
            obs: ``(N, env_obs_dim)`` observations, ``N >= 1``.
            reward: ``(N,)`` rewards.
        """
        seen = self.view(torch.as_tensor(np.asarray(obs), dtype=torch.float32))
        for net in (self.actor, self.actor_target, self.critic, self.critic_target):
            for module in net.modules():
                if isinstance(module, InputNormalizer):
                    module.fit(seen)
        self.reward_scale = 1.0 / max(float(np.std(reward)), 1e-8)
        self.normalization_fitted = True

    def view(self, obs: torch.Tensor) -> torch.Tensor:
        """What the agent sees of an observation batch."""
        return obs if self.observation_indices is None else obs[:, self.observation_indices]

    @torch.no_grad()
    def act(self, obs: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """Deterministic actions (deterministic gates), plus exploration noise if ``rng`` given.

        Args:
            obs: ``(n, env_obs_dim)`` float32.
            rng: Generator of the exploration noise; ``None`` for evaluation.

        Returns:
            ``(n, act_dim)`` float32 actions in ``[-1, 1]``.
        """
        self.actor.eval()
        action = self.actor(self.view(torch.as_tensor(obs, dtype=torch.float32))).numpy()
        self.actor.train()
        if rng is not None:
            action = action + rng.normal(0.0, self.config.exploration_noise, action.shape)
        return np.clip(action, -1.0, 1.0).astype(np.float32)

    @torch.no_grad()
    def target_values(self, batch: Transitions) -> torch.Tensor:
        """TD targets ``c r + gamma (1 - terminated) min_i Q_i'(s', pi'(s') + clip(eps))``, (B,),
        with ``c = reward_scale`` (1 unless normalised)."""
        cfg = self.config
        next_obs = self.view(batch.next_obs)
        noise = torch.randn(batch.action.shape, generator=self.generator) * cfg.target_noise
        noise = noise.clamp(-cfg.target_noise_clip, cfg.target_noise_clip)
        next_action = (self.actor_target(next_obs) + noise).clamp(-1.0, 1.0)
        next_q = self.critic_target(next_obs, next_action).min(dim=0).values
        reward = batch.reward * self.reward_scale
        return reward + cfg.gamma * (1.0 - batch.terminated) * next_q

    def update(self, batch: Transitions) -> dict[str, float]:
        """One TD3 gradient step on a batch; returns the losses (``actor_loss`` when updated)."""
        cfg = self.config
        obs = self.view(batch.obs)

        # Targets: smoothed target policy, clipped double Q, no bootstrap after a termination.
        target = self.target_values(batch)

        # Critic loss: both Q networks regress on the same target.
        q = self.critic(obs, batch.action)
        critic_loss = ((q - target) ** 2).mean(dim=1).sum()
        self.critic_optimizer.zero_grad(set_to_none=True)
        critic_loss.backward()
        if cfg.max_grad_norm:
            nn.utils.clip_grad_norm_(self.critic.parameters(), cfg.max_grad_norm)
        self.critic_optimizer.step()
        self.updates += 1
        metrics = {"critic_loss": critic_loss.item(), "q": q[0].mean().item()}

        # Delayed actor update, then Polyak averaging of both targets.
        if self.updates % cfg.policy_delay == 0:
            q_actor = self.critic.q1(obs, self.actor(obs))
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
            self._polyak(self.actor, self.actor_target)
            self._polyak(self.critic, self.critic_target)
            metrics["actor_loss"] = actor_loss.item()
            metrics["regularization"] = float(regularization.detach())
        return metrics

    @torch.no_grad()
    def _polyak(self, online: nn.Module, target: nn.Module) -> None:
        online_params = list(online.parameters())
        target_params = list(target.parameters())
        torch._foreach_lerp_(target_params, online_params, self.config.tau)

    def state_dict(self) -> dict:
        """Networks, optimisers, update count and the update-noise generator state."""
        return {
            "actor": self.actor.state_dict(),
            "actor_target": self.actor_target.state_dict(),
            "critic": self.critic.state_dict(),
            "critic_target": self.critic_target.state_dict(),
            "actor_optimizer": self.actor_optimizer.state_dict(),
            "critic_optimizer": self.critic_optimizer.state_dict(),
            "updates": self.updates,
            "reward_scale": self.reward_scale,
            "normalization_fitted": self.normalization_fitted,
            "generator": self.generator.get_state(),
            "config": asdict(self.config),
        }

    def load_state_dict(self, state: dict) -> None:
        """Restore from :meth:`state_dict`."""
        for name in ("actor", "actor_target", "critic", "critic_target"):
            getattr(self, name).load_state_dict(state[name])
        self.actor_optimizer.load_state_dict(state["actor_optimizer"])
        self.critic_optimizer.load_state_dict(state["critic_optimizer"])
        self.updates = int(state["updates"])
        self.reward_scale = float(state["reward_scale"])
        self.normalization_fitted = bool(state["normalization_fitted"])
        self.generator.set_state(state["generator"])
