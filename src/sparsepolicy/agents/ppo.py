"""PPO (Schulman et al. 2017) with the clipped objective and GAE, around a pluggable actor.

The deterministic actor is the mean of a Gaussian with a learned, state-independent log-std
(``policies.GaussianPolicy`` with ``squash=False``); the environment receives the sample clipped
to ``[-1, 1]`` and the log-density is of the unclipped sample. The actor's regulariser enters
the policy loss at the same single seam as in TD3 and SAC. The test-time policy is the actor
itself, so a sparse polynomial actor exports the same ``tanh`` law as under TD3.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar, NamedTuple

import numpy as np
import torch
from torch import nn

from sparsepolicy._fields import check_fields, option
from sparsepolicy.agents.base import WIDTHS, Agent, valid_widths
from sparsepolicy.policies.stochastic import GaussianPolicy

__all__ = ["PPO", "PPOConfig", "Rollout", "generalized_advantages"]


@dataclass(frozen=True)
class PPOConfig:
    """PPO hyperparameters (Schulman et al. 2017, table 3, the MuJoCo setting), with the gradient
    clipping and advantage normalisation of the authors' baselines code."""

    section: ClassVar[str] = "ppo"

    gamma: float = option(0.99, "Discount factor of the return the value network estimates.")
    gae_lambda: float = option(
        0.95, "Lambda of the generalised advantage estimate (0: one-step TD, 1: Monte Carlo)."
    )
    clip_range: float = option(
        0.2, "Epsilon of the clipped surrogate: the policy ratio earns nothing beyond 1 +- epsilon."
    )
    lr: float = option(3e-4, "Adam learning rate of the policy and the value network.")
    epochs: int = option(10, "Passes over each round's data.")
    minibatch_size: int = option(64, "Transitions per gradient step.")
    actor_hidden: tuple[int, ...] = option(
        (64, 64), "Hidden layer widths of the DNN actor (ReLU; sparse laws ignore it)."
    )
    value_hidden: tuple[int, ...] = option(
        (64, 64), "Hidden layer widths of the value network (tanh)."
    )
    init_log_std: float = option(
        0.0, "Initial log-std of the Gaussian around the actor (state-independent, learned)."
    )
    value_coef: float = option(0.5, "Weight of the value loss in the joint loss.")
    entropy_coef: float = option(0.0, "Weight of the entropy bonus in the policy loss.")
    max_grad_norm: float = option(
        0.5, "Clip the global gradient norm of policy and value to this (0: no clipping)."
    )

    def __post_init__(self) -> None:
        check_fields(
            self,
            "ppo.",
            {
                "gamma": (lambda v: 0 <= v <= 1, "in [0, 1]"),
                "gae_lambda": (lambda v: 0 <= v <= 1, "in [0, 1]"),
                "clip_range": (lambda v: v > 0, "> 0"),
                "lr": (lambda v: v > 0, "> 0"),
                "epochs": (lambda v: v >= 1, ">= 1"),
                "minibatch_size": (lambda v: v >= 1, ">= 1"),
                "actor_hidden": (valid_widths, WIDTHS),
                "value_hidden": (valid_widths, WIDTHS),
                "init_log_std": (lambda v: -5 <= v <= 2, "in [-5, 2]"),
                "value_coef": (lambda v: v >= 0, ">= 0"),
                "entropy_coef": (lambda v: v >= 0, ">= 0"),
                "max_grad_norm": (lambda v: v >= 0, ">= 0"),
            },
        )


class Rollout(NamedTuple):
    """One round of lockstep episodes, arrays ``(T, n)`` over steps and sub-envs (``obs`` and
    ``next_obs`` ``(T, n, env_obs_dim)``, ``action`` ``(T, n, act_dim)``, the unclipped sample).

    ``valid`` (bool) marks the steps an env was still in its episode; ``terminated`` (bool)
    stops the bootstrap, ``ended`` (bool, terminated or truncated) stops the advantage recursion.
    """

    obs: np.ndarray
    action: np.ndarray
    log_prob: np.ndarray
    reward: np.ndarray
    next_obs: np.ndarray
    terminated: np.ndarray
    ended: np.ndarray
    valid: np.ndarray


def generalized_advantages(
    reward: np.ndarray,
    value: np.ndarray,
    next_value: np.ndarray,
    terminated: np.ndarray,
    ended: np.ndarray,
    gamma: float,
    lam: float,
) -> np.ndarray:
    """GAE (Schulman et al. 2016) over time-major arrays ``(T, n)``.

    ``delta_t = r_t + gamma (1 - terminated_t) V(s_{t+1}) - V(s_t)`` and
    ``A_t = delta_t + gamma lam (1 - ended_t) A_{t+1}``: a time-limit truncation bootstraps from
    ``V`` of the real last observation but does not carry advantages across the episode end.
    """
    delta = reward + gamma * (1.0 - terminated) * next_value - value
    advantages = np.zeros_like(delta)
    running = np.zeros(delta.shape[1:], dtype=delta.dtype)
    for t in range(delta.shape[0] - 1, -1, -1):
        running = delta[t] + gamma * lam * (1.0 - ended[t]) * running
        advantages[t] = running
    return advantages


def _value_network(obs_dim: int, hidden: Sequence[int]) -> nn.Sequential:
    widths = (obs_dim, *hidden)
    layers: list[nn.Module] = []
    for w_in, w_out in itertools.pairwise(widths):
        layers += [nn.Linear(w_in, w_out), nn.Tanh()]
    layers.append(nn.Linear(widths[-1], 1))
    return nn.Sequential(*layers)


class PPO(Agent):
    """Proximal policy optimisation with a Gaussian around the given actor.

    Args:
        actor: Deterministic actor (``forward``, ``regularization_loss``, ``act_dim``).
        obs_dim: Observation size the agent sees.
        act_dim: Action size.
        config: Hyperparameters.
        seed: Seeds the value-network initialisation and the minibatch order.
        observation_indices: If given, actor and value see only these observation entries.
        time_feature: The value network also sees the time-to-go column (``Agent``).
    """

    collection = "rollout"
    checkpointed_modules = ("policy", "value")
    checkpointed_optimizers = ("optimizer",)

    def __init__(
        self,
        actor: nn.Module,
        obs_dim: int,
        act_dim: int,
        config: PPOConfig,
        seed: int = 0,
        observation_indices: Sequence[int] | None = None,
        time_feature: bool = False,
    ):
        super().__init__(actor, obs_dim, act_dim, config, seed, observation_indices, time_feature)
        self.value = self.seeded(lambda: _value_network(self.critic_obs_dim, config.value_hidden))
        self.policy = GaussianPolicy(actor, squash=False, init_log_std=config.init_log_std)
        self._params = [*self.policy.parameters(), *self.value.parameters()]
        self.optimizer = torch.optim.Adam(self._params, lr=config.lr, eps=1e-5)

    def explore_action(self, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """A sample of the behaviour policy (:meth:`explore`)."""
        return self.explore(obs, rng)[0]

    @torch.no_grad()
    def explore(self, obs: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """A sample of the behaviour policy and its log-density.

        The behaviour policy uses deterministic gates, as TD3's and SAC's collection does; the
        update evaluates log-densities with sampled gates (training mode), so for the L0 actor
        the first epoch's ratios are not exactly 1 (the clip fraction in the metrics shows it).

        Returns:
            The unclipped action ``(n, act_dim)`` float32 (the env gets it clipped to
            ``[-1, 1]``) and ``log_prob (n,)``.
        """
        x = self.view(self.tensor(obs))
        with self.test_mode():
            mean = self.policy.mean(x)
            eps = self.tensor(rng.normal(0.0, 1.0, mean.shape))
            action = mean + self.policy.std() * eps
            log_prob, _ = self.policy.log_prob(x, action)
        return action.cpu().numpy(), log_prob.cpu().numpy()

    def learn(self, rollout: Rollout) -> dict[str, float]:
        """``epochs`` passes of clipped-surrogate minibatch steps over one round's data."""
        cfg = self.config
        valid = rollout.valid.astype(bool)
        all_obs = self.tensor(rollout.obs)
        obs, value_obs = self.view(all_obs), self.critic_view(all_obs)
        next_value_obs = self.critic_view(self.tensor(rollout.next_obs))
        with torch.no_grad():
            value = self.value(value_obs).squeeze(-1).cpu().numpy()
            next_value = self.value(next_value_obs).squeeze(-1).cpu().numpy()
        advantages = generalized_advantages(
            rollout.reward * valid,
            value * valid,
            next_value * valid,
            rollout.terminated,
            rollout.ended | ~valid,
            cfg.gamma,
            cfg.gae_lambda,
        )
        returns = advantages + value
        flat = {
            "obs": obs[valid],
            "value_obs": value_obs[valid],
            "action": self.tensor(rollout.action[valid]),
            "log_prob": self.tensor(rollout.log_prob[valid]),
            "advantage": self.tensor(advantages[valid]),
            "return": self.tensor(returns[valid]),
        }
        n = flat["obs"].shape[0]
        stats: dict[str, list[float]] = {"actor_loss": [], "critic_loss": [], "clip_fraction": []}
        diagnostics = {
            "q_mean": float(value[valid].mean()),  # the value network's scale
            "target_mean": float(returns[valid].mean()),
        }
        for _ in range(cfg.epochs):
            order = torch.randperm(n, generator=self.generator, device=self.device)
            for start in range(0, n, cfg.minibatch_size):
                idx = order[start : start + cfg.minibatch_size]
                metrics = self.update({k: v[idx] for k, v in flat.items()})
                for k in stats:
                    stats[k].append(metrics[k])
        return {**{k: float(np.mean(v)) for k, v in stats.items()}, **diagnostics}

    def update(self, batch: dict[str, torch.Tensor]) -> dict[str, float]:
        """One gradient step on a minibatch (``obs``, ``value_obs``, ``action``, ``log_prob``,
        ``advantage``, ``return``)."""
        cfg = self.config
        advantage = batch["advantage"]
        if advantage.numel() > 1:
            advantage = (advantage - advantage.mean()) / (advantage.std() + 1e-8)
        log_prob, entropy = self.policy.log_prob(batch["obs"], batch["action"])
        ratio = (log_prob - batch["log_prob"]).exp()
        clipped = ratio.clamp(1 - cfg.clip_range, 1 + cfg.clip_range)
        surrogate = torch.minimum(ratio * advantage, clipped * advantage).mean()
        value_loss = (self.value(batch["value_obs"]).squeeze(-1) - batch["return"]).square().mean()
        # The single seam: the actor's own regulariser (L0 / L1 penalty, or zero).
        regularization = self.policy.regularization_loss()
        policy_loss = -surrogate - cfg.entropy_coef * entropy.mean() + regularization
        loss = policy_loss + cfg.value_coef * value_loss
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if cfg.max_grad_norm:
            nn.utils.clip_grad_norm_(self._params, cfg.max_grad_norm)
        self.optimizer.step()
        self.updates += 1
        return {
            "actor_loss": policy_loss.item(),
            "critic_loss": value_loss.item(),
            "clip_fraction": float(((ratio - 1).abs() > cfg.clip_range).float().mean()),
        }
