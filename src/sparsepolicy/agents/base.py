"""What every algorithm shares: the actor, the hyperparameters, the observation view, seeding."""

from __future__ import annotations

import contextlib
import copy
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict
from typing import Any, ClassVar, TypeVar

import numpy as np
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
    """Base of TD3, DDPG, SAC, PPO, ARS and APG (no learning of its own).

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

    #: How the agent learns from its episodes: ``"replay"`` (transitions into a replay buffer,
    #: gradient steps on samples of it), ``"rollout"`` (each round's rollout, learned from
    #: once with ``explore`` and ``learn``), ``"search"`` (the returns of perturbed laws: ARS)
    #: or ``"gradient"`` (windows of a differentiable rollout: APG); training picks its
    #: collection by it.
    collection: ClassVar[str] = "replay"
    #: What :meth:`state_dict` holds, by attribute name (each algorithm names its own): modules
    #: and optimisers (their state dicts), tensors (copied) and plain numbers.
    checkpointed_modules: ClassVar[tuple[str, ...]] = ("actor",)
    checkpointed_optimizers: ClassVar[tuple[str, ...]] = ()
    checkpointed_tensors: ClassVar[tuple[str, ...]] = ()
    checkpointed_numbers: ClassVar[tuple[str, ...]] = ("updates",)
    #: What ``AGENTS`` builds of the algorithm: its DNN agent (``trains_mlp``) and its sparse
    #: laws, per actuator and shared, with these sparsities.
    trains_mlp: ClassVar[bool] = True
    sparsities: ClassVar[tuple[str, ...]] = ("l0", "l1")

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
        self.device = torch.device("cpu")
        self.generator = torch.Generator().manual_seed(seed)
        self.updates = 0

    def to(self, device: str | torch.device) -> Agent:
        """Move the agent to ``device`` before it learns: its networks (in place, so the
        optimisers keep their parameters), its tensors, and the update-noise generator, which
        is seeded again on the device (each device has its own random stream, so a run on a
        GPU is not the CPU run's twin). The replay buffer and the env stay where they are:
        batches and observations cross to the device (:meth:`tensor`) and actions back.

        Raises:
            ValueError: if the agent has already been updated (its optimisers hold state).
        """
        device = torch.device(device)
        if device == self.device:
            return self
        if self.updates:
            raise ValueError("an agent moves to a device before its first update")
        # swapped in place, so every optimiser and parameter list keeps pointing at them
        swap = torch.__future__.get_swap_module_params_on_conversion()
        torch.__future__.set_swap_module_params_on_conversion(True)
        try:
            for name in self.checkpointed_modules:
                getattr(self, name).to(device)
        finally:
            torch.__future__.set_swap_module_params_on_conversion(swap)
        for name in self.checkpointed_tensors:
            tensor = getattr(self, name)
            tensor.data = tensor.data.to(device)  # the same leaf, which an optimiser holds
        if self.observation_indices is not None:
            self.observation_indices = self.observation_indices.to(device)
        self.device = device
        self.generator = torch.Generator(device).manual_seed(self.seed)
        return self

    def tensor(self, array: np.ndarray | torch.Tensor) -> torch.Tensor:
        """``array`` as a float32 tensor on the agent's device."""
        return torch.as_tensor(array, dtype=torch.float32, device=self.device)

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
        """The actor in eval mode (deterministic gates) inside the block; the mode it was in
        after."""
        was_training = self.actor.training
        self.actor.eval()
        try:
            yield
        finally:
            self.actor.train(was_training)

    @torch.no_grad()
    def act(self, obs: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """The deterministic policy (deterministic gates), or with ``rng`` the algorithm's
        behaviour policy (:meth:`explore_action`).

        Args:
            obs: ``(n, env_obs_dim)`` float32 (a trailing time column is ignored).
            rng: Generator of the exploration; ``None`` for evaluation.

        Returns:
            ``(n, act_dim)`` float32 actions in ``[-1, 1]``.
        """
        if rng is None:
            with self.test_mode():
                action = self.actor(self.view(self.tensor(obs)))
            action = action.cpu().numpy()
        else:
            action = self.explore_action(obs, rng)
        return np.clip(action, -1.0, 1.0).astype(np.float32)

    def explore_action(self, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """The behaviour policy's actions ``(n, act_dim)`` (clipped by :meth:`act`)."""
        raise NotImplementedError

    def fix_actor_mask(self, keep: torch.Tensor) -> None:
        """Fix the sparse actor's support to the bool ``keep`` (pruning; gates off, no penalty):
        in the actor and in every copy of it the algorithm keeps (TD3's target actor), so the
        target policy is the same law. The optimiser state carries on.

        Raises:
            ValueError: If the actor has no fixable support (a dense network).
        """
        if not hasattr(self.actor, "fix_mask"):
            raise ValueError(f"the actor ({type(self.actor).__name__}) has no support to fix")
        # fix_mask is idempotent, so the actor may also be one of the checkpointed modules
        for module in (self.actor, *(getattr(self, n) for n in self.checkpointed_modules)):
            if hasattr(module, "fix_mask"):
                module.fix_mask(keep)

    def state_dict(self) -> dict:
        """The checkpointed attributes, the update-noise generator state and the config."""
        names = (*self.checkpointed_modules, *self.checkpointed_optimizers)
        state: dict[str, Any] = {name: getattr(self, name).state_dict() for name in names}
        for name in self.checkpointed_tensors:
            state[name] = getattr(self, name).detach().clone()
        for name in self.checkpointed_numbers:
            state[name] = getattr(self, name)
        state["generator"] = self.generator.get_state()
        state["config"] = asdict(self.config)
        return state

    def load_state_dict(self, state: dict) -> None:
        """Restore from :meth:`state_dict` (copied: the optimisers would otherwise share their
        moment tensors with ``state``'s owner)."""
        state = copy.deepcopy(state)
        for name in (*self.checkpointed_modules, *self.checkpointed_optimizers):
            getattr(self, name).load_state_dict(state[name])
        with torch.no_grad():
            for name in self.checkpointed_tensors:
                getattr(self, name).copy_(state[name])
        for name in self.checkpointed_numbers:
            setattr(self, name, type(getattr(self, name))(state[name]))
        self.generator.set_state(state["generator"])
