"""A sensor model run as a task: a gymnasium env of the model, and its differentiable step.

:class:`SensorModelTask` is an :class:`~sparsepolicy.envs.ExternalTask` whose env steps a
:class:`~sparsepolicy.models.SensorModel` (:class:`SensorModelEnv`), with the source task's
parameters, names, layout, episode length and cost weight, so that every agent trains inside
it as it would on the task. Unlike a user's env it is a torch function of its inputs
(:class:`SensorControl`), so the gradient trainers (APG) run in it too: the fast law, for a
simulator the product can only step.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
from dataclasses import dataclass
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import torch

from sparsepolicy.envs import ExternalTask, StepResult
from sparsepolicy.models.sensor import SensorModel

__all__ = ["SensorControl", "SensorModelEnv", "SensorModelTask", "sensor_model_task"]


def _reward_bound(model: SensorModel, alpha: float) -> float:
    """The largest per-step cost of a model state within its bound: a blown-up episode pays
    it for every step left, so blowing up never pays (a PDE's rule)."""
    c1, c2 = model.peak_costs
    return c1 + alpha * c2


class SensorModelEnv(gym.Env):
    """One episode of a sensor model: observation its sensors ``(Ns,)``, action the source
    env's box, ``info`` its ``state_cost`` and ``action_cost``. It starts from one of the
    model's recorded first observations (drawn with ``self.np_random``) at the ``mu`` of
    ``reset(options={"mu": mu})``; a state beyond the model's bound (or not finite) ends the
    episode, charged the reward bound for every step left.

    Args:
        model: The model.
        alpha: Weight of ``c2`` in the reward.
        max_episode_steps: The episode length the charge counts from.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}

    def __init__(self, model: SensorModel, alpha: float, max_episode_steps: int):
        self.model = model
        self.max_episode_steps = int(max_episode_steps)
        self.penalty = _reward_bound(model, alpha)
        big = np.finfo(np.float32).max
        self.observation_space = gym.spaces.Box(-big, big, (model.n_sensors,), np.float32)
        self.action_space = gym.spaces.Box(
            model.action_low.astype(np.float32), model.action_high.astype(np.float32)
        )
        self.mu = np.zeros(len(model.parameter_names))
        self.h = np.zeros(model.state_size)  # the model state: observation, its past
        self.steps = 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if options is not None and options.get("mu") is not None:
            self.mu = np.asarray(options["mu"], np.float64)
        start = self.model.starts[self.np_random.integers(len(self.model.starts))]
        with torch.no_grad():
            self.h = self.model.initial_state(torch.as_tensor(start[None]))[0].numpy()
        self.steps = 0
        return start.astype(np.float32), {}

    def step(self, action):
        low, high = self.model.action_low, self.model.action_high
        a = 2.0 * (np.asarray(action, np.float64) - low) / (high - low) - 1.0
        h, c1, c2 = self.model.step_numpy(self.h[None], a[None], self.mu[None])
        self.steps += 1
        s = h[0, : self.model.n_sensors]
        blowup = not np.all(np.isfinite(s)) or np.abs(s).max() > self.model.bound
        state_cost = float(c1[0])
        if blowup:
            state_cost = self.penalty * (self.max_episode_steps - self.steps + 1)
            h = np.zeros_like(h)
        self.h = h[0]
        info = {"state_cost": state_cost, "action_cost": float(c2[0])}
        return (
            self.h[: self.model.n_sensors].astype(np.float32),
            -state_cost,
            bool(blowup),
            False,
            info,
        )


@dataclass(frozen=True, eq=False)
class SensorModelTask(ExternalTask):
    """An :class:`ExternalTask` that steps a sensor model (build it with
    :func:`sensor_model_task`); gradients run through it (:meth:`control`).

    Attributes:
        model: The sensor model.
    """

    model: SensorModel | None = None

    #: A torch function of its inputs: the gradient trainers run in it.
    differentiable: ClassVar[bool] = True

    @property
    def real_steps(self) -> int:
        """Control steps of the true task the model cost."""
        return self.model.real_steps

    def reward_bound(self) -> float:
        return _reward_bound(self.model, self.alpha)

    def control(self) -> SensorControl:
        """The model's control step as a torch function (the gradient collection's)."""
        return SensorControl(self)


def sensor_model_task(model: SensorModel, source: ExternalTask) -> SensorModelTask:
    """``model`` as a task in ``source``'s setting: its parameters, names, layout, episode
    length, cost weight, presets and ``"auto"`` values, stepping in this process; named
    ``model-<task>-<digest of the model>``."""
    fields = {f.name: getattr(source, f.name) for f in dataclasses.fields(ExternalTask)}
    dynamics = {k: v for k, v in model.to_dict().items() if k != "real_steps"}
    digest = hashlib.sha1(json.dumps(dynamics, sort_keys=True).encode()).hexdigest()
    fields.update(
        make=functools.partial(SensorModelEnv, model, source.alpha, source.max_episode_steps),
        name=f"model-{source.name}-{digest[:12]}",  # one name per model, as a field model's
        mu_via="reset",
        observation_has_mu=False,
        cost="state_cost",
        action_cost="action_cost",
        workers=0,
    )
    return SensorModelTask(**fields, model=model)


@dataclass(frozen=True)
class _Terms:
    mu: torch.Tensor
    observed: torch.Tensor


class SensorControl:
    """:class:`SensorModelTask`'s control step in torch, with the interface of
    :class:`~sparsepolicy.envs.DifferentiableControl` that the gradient collection uses:
    the state is the model's, ``(B, state_size)`` float64: the observation and its past."""

    def __init__(self, task: SensorModelTask):
        self.task = task
        self.model = task.model
        self._scale = torch.as_tensor(task.parameters.obs_scale, dtype=torch.float64)

    def begin(self, env, seed: int, mu: np.ndarray) -> tuple[torch.Tensor, _Terms]:
        """Reset ``env`` (the task's vector env) and return its states and parameter terms."""
        obs, info = env.reset(seed=seed, options={"mu": mu})
        first = torch.as_tensor(np.asarray(obs, np.float64)[:, : self.model.n_sensors])
        state = self.model.initial_state(first)
        mu_t = torch.as_tensor(np.asarray(info["mu"], np.float64))
        return state, _Terms(mu_t, mu_t / self._scale)

    def observe(self, state: torch.Tensor, terms: _Terms) -> torch.Tensor:
        return torch.cat([self.model.observation(state), terms.observed], dim=1)

    def step(self, state: torch.Tensor, action: torch.Tensor, terms: _Terms) -> StepResult:
        action = action.to(torch.float64)
        state_cost, action_cost = self.model.costs(state, action, terms.mu)
        after = self.model.step(state, action, terms.mu)
        peak = self.model.observation(after).detach().abs().amax(dim=1)
        blowup = ~torch.isfinite(peak) | (peak > self.model.bound)
        reward = -(state_cost + self.task.alpha * action_cost)
        return StepResult(after, reward, state_cost, action_cost, blowup)

    @staticmethod
    def restart(state: torch.Tensor, live: torch.Tensor) -> torch.Tensor:
        return torch.where(live[:, None], state, 0.0)

    @staticmethod
    def detach(state: torch.Tensor) -> torch.Tensor:
        return state.detach()

    def reward_bound(self) -> float:
        return self.task.reward_bound()
