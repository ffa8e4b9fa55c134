"""What every algorithm shares: the actor, the hyperparameters, the observation view, seeding."""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator, Sequence
from typing import Any, TypeVar

import torch
from torch import nn

from sparsepolicy.policies.actors import MAX_HIDDEN_WIDTH

__all__ = ["WIDTHS", "Agent", "valid_widths"]

T = TypeVar("T")

WIDTHS = f"a non-empty list of layer widths in [1, {MAX_HIDDEN_WIDTH}]"


def valid_widths(value: tuple[int, ...]) -> bool:
    """Hidden layer sizes: at least one, each in ``[1, MAX_WIDTH]``."""
    return len(value) >= 1 and all(1 <= w <= MAX_HIDDEN_WIDTH for w in value)


class Agent:
    """Base of TD3, DDPG, SAC and PPO (no learning of its own).

    Args:
        actor: The deterministic actor (the test-time policy).
        obs_dim: Observation size the agent sees (after ``observation_indices``).
        act_dim: Action size.
        config: The algorithm's hyperparameters.
        seed: Seeds the networks the algorithm builds (``seeded``) and its update noise
            (``generator``).
        observation_indices: If given, the agent sees only these observation entries
            (``td3-no-param``: the sensors, not ``mu``).
        time_feature: The learner's observations carry one more, last column, the fraction of
            the episode left (``time_limit = "time-to-go"``): the critics (or the value network)
            see it, the actor never does, so the policy stays a function of the env's
            observation. Acting works on observations with or without that column.
    """

    def __init__(
        self,
        actor: nn.Module,
        obs_dim: int,
        act_dim: int,
        config: Any,
        seed: int = 0,
        observation_indices: Sequence[int] | None = None,
        time_feature: bool = False,
    ):
        self.actor, self.config = actor, config
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.time_feature = bool(time_feature)
        if observation_indices is None and self.time_feature:
            observation_indices = range(obs_dim)  # drop the time column
        self.observation_indices = (
            None if observation_indices is None else torch.as_tensor(list(observation_indices))
        )
        self.seed = seed
        self.generator = torch.Generator().manual_seed(seed)
        self.updates = 0

    def seeded(self, build: Callable[[], T]) -> T:
        """``build()`` with torch's global RNG seeded by ``seed``, restored afterwards."""
        with torch.random.fork_rng():
            torch.manual_seed(self.seed)
            return build()

    @property
    def critic_obs_dim(self) -> int:
        """Observation size of the critics' (or value network's) input."""
        return self.obs_dim + self.time_feature

    def view(self, obs: torch.Tensor) -> torch.Tensor:
        """What the actor sees of observations ``(..., env_obs_dim[+1])``: ``(..., obs_dim)``."""
        return obs if self.observation_indices is None else obs[..., self.observation_indices]

    def critic_view(self, obs: torch.Tensor) -> torch.Tensor:
        """What the critics see: ``view(obs)``, then the time column if there is one,
        ``(..., critic_obs_dim)``."""
        if not self.time_feature:
            return self.view(obs)
        return torch.cat([self.view(obs), obs[..., -1:]], dim=-1)

    @contextlib.contextmanager
    def test_mode(self) -> Iterator[None]:
        """The actor in eval mode (deterministic gates) inside the block, training mode after."""
        self.actor.eval()
        try:
            yield
        finally:
            self.actor.train()
