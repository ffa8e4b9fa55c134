"""What every algorithm shares: the actor, the hyperparameters, the observation view, seeding."""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator, Sequence
from typing import Any, TypeVar

import torch
from torch import nn

__all__ = ["Agent"]

T = TypeVar("T")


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
    """

    def __init__(
        self,
        actor: nn.Module,
        obs_dim: int,
        act_dim: int,
        config: Any,
        seed: int = 0,
        observation_indices: Sequence[int] | None = None,
    ):
        self.actor, self.config = actor, config
        self.obs_dim, self.act_dim = obs_dim, act_dim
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

    def view(self, obs: torch.Tensor) -> torch.Tensor:
        """What the agent sees of observations ``(..., env_obs_dim)``."""
        return obs if self.observation_indices is None else obs[..., self.observation_indices]

    @contextlib.contextmanager
    def test_mode(self) -> Iterator[None]:
        """The actor in eval mode (deterministic gates) inside the block, training mode after."""
        self.actor.eval()
        try:
            yield
        finally:
            self.actor.train()
