"""Collection: how a round's episodes become learning, one interface, four implementations.

A round runs ``num_envs`` episodes and the learning they feed (:meth:`Collection.run_round`).
Three collections step the gymnasium vector env in lockstep
(:func:`~sparsepolicy.experiments.rollout.run_episodes`, :class:`EpisodeCollection`) and differ
in what they do between the steps; the fourth steps the differentiable control. Each agent
class declares which it needs (``Agent.collection``):

- :class:`ReplayCollection` (``"replay"``: TD3, DDPG, SAC) stores transitions in a replay
  buffer, acts randomly during warm-up, and takes the schedule's gradient steps (after every
  vector step or after the round);
- :class:`RolloutCollection` (``"rollout"``: PPO) keeps the round's rollout with the behaviour
  policy's samples and log-densities, and learns from it once the round is done;
- :class:`SearchCollection` (``"search"``: ARS) runs the round's perturbed laws, one per
  sub-env, and steps from their returns: no critic;
- :class:`GradientCollection` (``"gradient"``: APG) rolls the episodes out through the
  solver in torch (:class:`~sparsepolicy.envs.DifferentiableControl`) and gives the agent each
  window's differentiable return: no critic, no numpy in between.

The env-stepping ones tell the learner what the config's ``time_limit`` says about the
episode's end and append the time-to-go column under ``"time-to-go"``; all count how often the
actions sit at the bound.
"""

from __future__ import annotations

import abc
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from sparsepolicy.agents import ReplayBuffer, Rollout
from sparsepolicy.envs import (
    DifferentiableControl,
    ExternalTask,
    LayoutSymmetry,
    layout_symmetries,
    make_vec,
)
from sparsepolicy.experiments.config import TrainConfig
from sparsepolicy.experiments.rollout import Episodes, Step, run_episodes

__all__ = [
    "COLLECTIONS",
    "Collection",
    "EpisodeCollection",
    "GradientCollection",
    "ReplayCollection",
    "RolloutCollection",
    "RoundResult",
    "SearchCollection",
    "replay_images",
]

#: Fraction of executed action components with ``|a|`` at least this (clipped or saturated).
SATURATED = 0.99


@dataclass(frozen=True)
class RoundResult:
    """What a round gives the run's log: the episodes, the learner's update statistics (one
    dict per gradient step or PPO learning call), the fraction of saturated actions and the
    model's control steps of the round (a Dyna agent's imagined episodes)."""

    episodes: Episodes
    updates: list[dict[str, float]]
    saturation: float
    model_steps: int = 0


class Collection(abc.ABC):
    """One round of episodes and the learning they feed (see the module docstring).

    Args:
        config: The run's config (``num_envs``, ``seed``, ``time_limit``, schedule fields).
        env: The run's batched vector env (``autoreset_mode="Disabled"``).
        agent: The agent that acts and learns.
    """

    def __init__(self, config: TrainConfig, env, agent) -> None:
        self.config, self.env, self.agent = config, env, agent
        self.horizon = env.max_episode_steps

    @abc.abstractmethod
    def run_round(self, rng: np.random.Generator, round_index: int) -> RoundResult:
        """Collect round ``round_index``'s episodes with ``rng``, then learn from them.

        Raises:
            ValueError: The policy's actions are not finite (the learning diverged).
        """

    def state_dict(self) -> dict[str, np.ndarray]:
        """What a checkpoint must hold of the collection besides the agent (``{}``: nothing)."""
        return {}

    def load_state_dict(self, state: dict[str, np.ndarray]) -> None:  # noqa: B027
        """Restore :meth:`state_dict`."""

    def reset_seed(self, round_index: int) -> int:
        """The vector env's reset seed of round ``round_index`` (sub-env ``i``: ``+ i``)."""
        return self.config.seed * 1_000_003 + round_index * self.config.num_envs

    def grid_parameters(self, k: int, rng: np.random.Generator) -> np.ndarray:
        """``k`` parameters ``(k, P)`` of the training grid, without replacement while the grid
        lasts."""
        grid = self.env.pde.parameters.grid_points()
        return grid[rng.choice(len(grid), k, replace=k > len(grid))]


class EpisodeCollection(Collection):
    """A round as lockstep episodes of the vector env, with the algorithm's work between the
    steps (:meth:`action`, :meth:`store`) and after them (:meth:`learn`)."""

    def run_round(self, rng: np.random.Generator, round_index: int) -> RoundResult:
        n = self.config.num_envs
        mu = self.begin(round_index * n, rng)
        seed = self.reset_seed(round_index)
        episodes, saturated = self.episodes(self.env, rng, seed, mu, round_index * n)
        imagined = self.imagine(rng, round_index)
        updates = self.learn(rng)
        return RoundResult(episodes, updates, saturated, imagined)

    def episodes(
        self, env, rng: np.random.Generator, seed: int, mu: np.ndarray | None, done: int
    ) -> tuple[Episodes, float]:
        """One episode in every sub-env of ``env`` (reset with ``seed`` at ``mu``), each step
        stored (:meth:`store`), ``done`` episodes before it; the episodes and the fraction of
        saturated actions."""
        n = self.config.num_envs
        taken = np.zeros(n)  # control steps each sub-env has taken
        saturated = np.zeros(n)

        def act(obs: np.ndarray) -> np.ndarray:
            action = self.action(self.learner_obs(obs, taken), rng)
            if not np.all(np.isfinite(action)):
                raise ValueError(_diverged(done))
            return action

        def on_step(step: Step) -> None:
            ended = step.terminated | step.truncated
            # What the learner takes as the episode's end (no bootstrap from next_obs).
            terminal = step.terminated if self.config.learner_time_limit == "bootstrap" else ended
            seen = self.learner_obs(step.obs, step.steps)
            seen_next = self.learner_obs(step.next_obs, step.steps + 1)
            self.store(step, seen, seen_next, terminal, ended, rng)
            near_bound = (np.abs(step.action) >= SATURATED).mean(axis=1)
            saturated[:] += np.where(step.alive, near_bound, 0.0)
            taken[:] = step.steps + step.alive

        episodes = run_episodes(env, act, seed=seed, mu=mu, on_step=on_step)
        return episodes, float(saturated.sum() / episodes.steps.sum())

    def imagine(self, rng: np.random.Generator, round_index: int) -> int:
        """Episodes in a model after the round's real ones (Dyna); the model steps taken."""
        return 0

    def learner_obs(self, obs: np.ndarray, steps: np.ndarray) -> np.ndarray:
        """The observations as the learner sees them: with the time-to-go column
        ``(T - steps) / T`` appended under ``time_limit = "time-to-go"``."""
        if not self.agent.time_feature:
            return obs
        left = ((self.horizon - steps) / self.horizon).astype(np.float32)
        return np.concatenate([obs, left[:, None]], axis=1)

    def begin(self, episodes_done: int, rng: np.random.Generator) -> np.ndarray | None:
        """Prepare the round that starts after ``episodes_done`` episodes; the parameters of
        its episodes ``(num_envs, P)``, or ``None`` to draw them from the training grid."""
        return None

    @abc.abstractmethod
    def action(self, seen: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """The behaviour actions ``(n, act_dim)`` in ``[-1, 1]`` for the learner's view."""

    @abc.abstractmethod
    def store(
        self,
        step: Step,
        seen: np.ndarray,
        seen_next: np.ndarray,
        terminal: np.ndarray,
        ended: np.ndarray,
        rng: np.random.Generator,
    ) -> None:
        """Keep one vector step for learning (``terminal``: no bootstrap; ``ended``: the
        episode is over, by termination or time limit)."""

    @abc.abstractmethod
    def learn(self, rng: np.random.Generator) -> list[dict[str, float]]:
        """The round's learning after its episodes; each update's statistics."""


class ReplayCollection(EpisodeCollection):
    """Off-policy collection into a replay buffer (TD3, DDPG, SAC): random actions for the
    first ``warmup_episodes`` (the agent's exploration for a warm-started run), then the
    agent's exploration; ``updates_per_step`` gradient
    steps after every vector step (``schedule="step"``) or ``updates_per_episode`` per
    collected episode after the round (``"episode"``, the authors')."""

    def __init__(self, config: TrainConfig, env, agent) -> None:
        super().__init__(config, env, agent)
        self.buffer = ReplayBuffer(
            env.obs_dim + agent.time_feature, env.pde.n_actuators, config.buffer_size
        )
        self.warmup = True
        self.step_updates: list[dict[str, float]] = []  # schedule "step": this round's
        self.images = replay_images(config, env.pde)
        self.model_env = None  # Dyna: the model whose episodes the replay also takes
        self.imagined_rounds = 0  # this round's

    def imagine_in(self, model_env) -> None:
        """Add ``dyna_ratio`` rounds of episodes in ``model_env`` (the model's vector env) to
        the replay after every real round past the warm-up (Dyna)."""
        self.model_env = model_env

    def imagine(self, rng: np.random.Generator, round_index: int) -> int:
        """``dyna_ratio`` rounds of episodes in the model, under the agent's exploration, on
        training-grid parameters, stored as the real ones are (their updates are
        :meth:`learn`'s); the model steps taken."""
        self.imagined_rounds = 0
        if self.model_env is None or self.warmup:
            return 0
        n, steps = self.config.num_envs, 0
        for j in range(self.config.dyna_ratio):
            # the model's own reset seeds, apart from the real rounds'
            seed = self.reset_seed(round_index) + (j + 1) * 7_919 * n
            mu = self.grid_parameters(n, rng)
            episodes, _ = self.episodes(self.model_env, rng, seed, mu, round_index * n)
            steps += int(episodes.steps.sum())
            self.imagined_rounds += 1
        return steps

    def begin(self, episodes_done: int, rng: np.random.Generator) -> None:
        self.warmup = episodes_done < self.config.warmup_episodes
        self.step_updates = []
        normalize = getattr(self.config.algorithm_config, "normalize", False)
        if normalize and not self.warmup and not self.agent.normalization_fitted:
            size = len(self.buffer)
            self.agent.fit_normalization(self.buffer.obs[:size], self.buffer.reward[:size])

    def action(self, seen: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        # a warm-started law explores from where it is, not from random actions
        if self.warmup and self.config.init_from is None:
            shape = (len(seen), self.env.pde.n_actuators)
            return rng.uniform(-1, 1, shape).astype(np.float32)
        return self.agent.act(seen, rng)

    def store(self, step, seen, seen_next, terminal, ended, rng) -> None:
        rows = np.flatnonzero(step.alive)
        obs, action, reward, next_obs = (
            seen[rows],
            step.action[rows],
            step.reward[rows],
            seen_next[rows],
        )
        self.buffer.add(obs, action, reward, next_obs, terminal[rows])
        for g in self.images:
            self.buffer.add(
                g.observations(obs),
                g.actions(action),
                reward,
                g.observations(next_obs),
                terminal[rows],
            )
        if self.config.schedule == "step" and not self.warmup:
            self.step_updates += [self._update(rng) for _ in range(self.config.updates_per_step)]

    def learn(self, rng: np.random.Generator) -> list[dict[str, float]]:
        if self.config.schedule == "step" or self.warmup:
            return self.step_updates
        # every collected episode, real or imagined, brings its updates
        episodes = self.config.num_envs * (1 + self.imagined_rounds)
        return [self._update(rng) for _ in range(self.config.updates_per_episode * episodes)]

    def _update(self, rng: np.random.Generator) -> dict[str, float]:
        batch = self.buffer.sample(self.agent.config.batch_size, rng, self.agent.device)
        return self.agent.update(batch)

    def state_dict(self) -> dict[str, np.ndarray]:
        return self.buffer.state_dict()

    def load_state_dict(self, state: dict[str, np.ndarray]) -> None:
        self.buffer.load_state_dict(state)


class RolloutCollection(EpisodeCollection):
    """On-policy collection (PPO): the round's rollout, with the behaviour policy's unclipped
    samples and their log-densities, is learned from once (``agent.learn``) and dropped."""

    def __init__(self, config: TrainConfig, env, agent) -> None:
        super().__init__(config, env, agent)
        self.rollout: list[tuple[np.ndarray, ...]] = []
        self.behaviour: dict[str, np.ndarray] = {}

    def action(self, seen: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        self.behaviour["sample"], self.behaviour["log_prob"] = self.agent.explore(seen, rng)
        return np.clip(self.behaviour["sample"], -1.0, 1.0)

    def store(self, step, seen, seen_next, terminal, ended, rng) -> None:
        sample, log_prob = self.behaviour["sample"], self.behaviour["log_prob"]
        self.rollout.append(
            (seen, sample, log_prob, step.reward, seen_next, terminal, ended, step.alive)
        )

    def learn(self, rng: np.random.Generator) -> list[dict[str, float]]:
        columns = (np.stack(column) for column in zip(*self.rollout, strict=True))
        self.rollout = []
        return [self.agent.learn(Rollout(*columns))]


class SearchCollection(EpisodeCollection):
    """Random search (ARS): each round runs the agent's perturbed laws, the two of each
    direction on the same ``num_envs / (2 directions)`` parameters of the training grid (drawn
    without replacement while the grid lasts), for ``ars.horizon`` control steps (at most the
    run's episode), and the agent steps from their returns."""

    def __init__(self, config: TrainConfig, env, agent) -> None:
        horizon = min(agent.config.horizon or np.inf, env.max_episode_steps)
        if horizon != env.max_episode_steps:
            env = make_vec(
                config.pde_entry.env_id,
                config.num_envs,
                autoreset_mode="Disabled",
                max_episode_steps=int(horizon),
                device=config.env_device,
            )
        super().__init__(config, env, agent)
        self.per_direction = config.num_envs // (2 * agent.config.directions)
        self.deltas = np.zeros(0)
        self.weights = None
        self.returns = np.zeros(config.num_envs)

    def begin(self, episodes_done: int, rng: np.random.Generator) -> np.ndarray:
        k = self.per_direction
        mu = self.grid_parameters(k, rng)
        self.deltas = self.agent.directions(rng)
        self.weights = self.agent.round_weights(self.deltas, k)
        self.returns = np.zeros(self.config.num_envs)
        return np.tile(mu, (2 * self.agent.config.directions, 1))

    def action(self, seen: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return self.agent.act_with(seen, self.weights)

    def store(self, step, seen, seen_next, terminal, ended, rng) -> None:
        self.returns += np.where(step.alive, step.reward, 0.0)

    def learn(self, rng: np.random.Generator) -> list[dict[str, float]]:
        return [self.agent.update(self.returns, self.deltas)]


class GradientCollection(Collection):
    """Analytic policy gradients (APG): each round's ``num_envs`` episodes on parameters of
    the training grid (without replacement while it lasts) run for ``apg.horizon`` control
    steps (at most the run's episode) through the differentiable control step, from the env's
    reset states. After every ``apg.window`` steps the agent takes a gradient step on the
    window's mean reward per step and episode, and the state goes on detached (truncated
    backpropagation through time). A row that blows up stops counting (its return takes the
    env's penalty for the steps left) and restarts from zero at the next window."""

    def __init__(self, config: TrainConfig, env, agent) -> None:
        super().__init__(config, env, agent)
        self.horizon = int(min(agent.config.horizon or np.inf, env.max_episode_steps))
        # a PDE's solver, or a task that is a torch function of its inputs (a sensor model)
        task = env.pde
        self.dynamics = (
            task.control()
            if isinstance(task, ExternalTask)
            else DifferentiableControl(task, env.control.solver)
        )

    def run_round(self, rng: np.random.Generator, round_index: int) -> RoundResult:
        n, window = self.config.num_envs, self.agent.config.window
        dynamics = self.dynamics
        state, terms = dynamics.begin(
            self.env, self.reset_seed(round_index), self.grid_parameters(n, rng)
        )
        alive = torch.ones(n, dtype=torch.bool)
        sums = torch.zeros(4, n, dtype=torch.float64)  # return, c1, c2, saturated, per row
        steps = torch.zeros(n, dtype=torch.float64)
        updates = []
        for start in range(0, self.horizon, window):
            stop = min(start + window, self.horizon)
            window_reward = torch.zeros((), dtype=torch.float64)
            for t in range(start, stop):
                action = self.agent.policy(dynamics.observe(state, terms))
                if not torch.isfinite(action).all():
                    raise ValueError(_diverged(round_index * n))
                result = dynamics.step(state, action, terms)
                window_reward = window_reward + torch.where(alive, result.reward, 0.0).sum() / n
                with torch.no_grad():
                    saturated = (action.abs() >= SATURATED).double().mean(dim=1)
                    row = torch.stack(
                        [result.reward, result.state_cost, result.action_cost, saturated]
                    )
                    sums += torch.where(alive, row, 0.0)
                    steps += alive
                    ended = alive & result.blowup  # the env's penalty replaces the step's
                    left = (self.horizon - t) * dynamics.reward_bound()
                    sums[0] -= torch.where(ended, left + result.reward, 0.0)
                    alive = alive & ~result.blowup
                # a blown-up row goes on from zero, out of the gradient (a zero gradient into
                # a finite state stays zero; one that overflowed makes the step skip)
                state = dynamics.restart(result.state, alive)
            updates.append(self.agent.update(window_reward / (stop - start)))
            state = dynamics.detach(state)
        returns, c1, c2, saturated = sums.numpy()
        taken = steps.numpy()
        episodes = Episodes(
            mu=terms.mu.detach().cpu().numpy().copy(),
            returns=returns,
            c1=c1 / taken,
            alpha_c2=self.env.pde.alpha * c2 / taken,
            steps=taken.astype(np.int64),
            blowup=~alive.numpy(),
        )
        return RoundResult(episodes, updates, float(saturated.sum() / taken.sum()))


def replay_images(config: TrainConfig, pde) -> list[LayoutSymmetry]:
    """The symmetries under whose images a replay collection also stores each transition: the
    PDE's layout symmetries but the identity with ``symmetry_replay``, else none.

    Raises:
        ValueError: ``symmetry_replay`` on a PDE whose layout has no symmetry but the identity.
    """
    if not config.symmetry_replay:
        return []
    images = layout_symmetries(pde)[1:]
    if not images:
        raise ValueError(
            f"symmetry_replay: the PDE {config.env!r} has no shift symmetry (none maps its "
            "sensors, actuators and dynamics onto themselves, with any sign flip of the "
            "parameters whose box is symmetric), so there is nothing to add to the replay"
        )
    return images


#: ``Agent.collection`` -> the collection class that feeds it.
COLLECTIONS: dict[str, Callable[..., Collection]] = {
    "replay": ReplayCollection,
    "rollout": RolloutCollection,
    "search": SearchCollection,
    "gradient": GradientCollection,
}


def _diverged(episodes_done: int) -> str:
    return (
        f"training diverged after {episodes_done} episodes: the policy's actions are NaN or inf, "
        "so the agent's weights are no longer finite (metrics.csv has each round's critic "
        "loss); a smaller learning rate or a max_grad_norm usually helps"
    )
