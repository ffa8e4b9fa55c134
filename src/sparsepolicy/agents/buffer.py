"""A preallocated replay buffer for vector-env collection.

Terminations and truncations are kept apart where it matters: only a termination stops the
bootstrap, so a time-limit truncation is stored as a normal transition whose ``next_obs`` is the
real last observation of the episode (gymnasium's ``final_obs`` under same-step autoreset).
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass

import numpy as np
import torch

__all__ = ["ReplayBuffer", "Transitions"]


@dataclass(frozen=True)
class Transitions:
    """A batch of transitions as float32 tensors: ``obs (B, obs_dim)``, ``action (B, act_dim)``,
    ``reward (B,)``, ``next_obs (B, obs_dim)``, ``terminated (B,)`` (1.0 where the episode
    terminated, i.e. no bootstrap)."""

    obs: torch.Tensor
    action: torch.Tensor
    reward: torch.Tensor
    next_obs: torch.Tensor
    terminated: torch.Tensor

    def to(self, device: str | torch.device) -> Transitions:
        """The batch on ``device``."""
        return Transitions(*(getattr(self, f.name).to(device) for f in dataclasses.fields(self)))


def _physical_memory() -> int | None:
    """Bytes of physical memory, if the OS tells."""
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


class ReplayBuffer:
    """Ring buffer of ``capacity`` transitions, preallocated as float32 numpy arrays.

    Args:
        obs_dim: Observation size.
        act_dim: Action size.
        capacity: Maximum number of transitions kept (oldest overwritten first).
    """

    FIELDS = ("obs", "action", "reward", "next_obs", "terminated")

    def __init__(self, obs_dim: int, act_dim: int, capacity: int):
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1; got {capacity}")
        needed = 4 * capacity * (2 * obs_dim + act_dim + 2)  # float32 fields
        available = _physical_memory()
        if available is not None and needed > 0.8 * available:
            raise ValueError(
                f"a replay buffer of {capacity:,} transitions needs {needed / 2**30:.1f} GiB; "
                f"this machine has {available / 2**30:.1f} GiB (lower buffer_size)"
            )
        self.capacity = int(capacity)
        self.obs = np.zeros((capacity, obs_dim), np.float32)
        self.action = np.zeros((capacity, act_dim), np.float32)
        self.reward = np.zeros(capacity, np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), np.float32)
        self.terminated = np.zeros(capacity, np.float32)
        self.position = 0
        self.size = 0

    def __len__(self) -> int:
        return self.size

    def add(self, obs, action, reward, next_obs, terminated) -> None:
        """Append ``n`` transitions (leading axis ``n``; a vector env step gives ``n = num_envs``).

        ``terminated`` must be the env's termination flag only, never ``terminated | truncated``.
        """
        obs = np.asarray(obs, np.float32)
        n = obs.shape[0]
        if n > self.capacity:
            raise ValueError(f"cannot add {n} transitions to a buffer of capacity {self.capacity}")
        idx = (self.position + np.arange(n)) % self.capacity
        self.obs[idx] = obs
        self.action[idx] = action
        self.reward[idx] = reward
        self.next_obs[idx] = next_obs
        self.terminated[idx] = np.asarray(terminated, np.float32)
        self.position = int((self.position + n) % self.capacity)
        self.size = int(min(self.size + n, self.capacity))

    def sample(
        self, batch_size: int, rng: np.random.Generator, device: str | torch.device = "cpu"
    ) -> Transitions:
        """Draw ``batch_size`` transitions uniformly with replacement, as torch tensors on
        ``device`` (the buffer itself is host memory: a batch is a few tens of kB)."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        idx = rng.integers(0, self.size, size=batch_size)
        return Transitions(*(torch.from_numpy(getattr(self, f)[idx]) for f in self.FIELDS)).to(
            device
        )

    def state_dict(self) -> dict[str, np.ndarray]:
        """The filled part of the buffer and its ring position (for checkpoints)."""
        state = {f: getattr(self, f)[: self.size].copy() for f in self.FIELDS}
        state["meta"] = np.array([self.position, self.size, self.capacity], np.int64)
        return state

    def load_state_dict(self, state: dict[str, np.ndarray]) -> None:
        """Restore from :meth:`state_dict` (the capacity must match)."""
        position, size, capacity = (int(v) for v in state["meta"])
        if capacity != self.capacity:
            raise ValueError(f"checkpoint buffer capacity {capacity} != {self.capacity}")
        for f in self.FIELDS:
            getattr(self, f)[:size] = state[f]
        self.position, self.size = position, size
