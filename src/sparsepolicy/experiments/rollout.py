"""The one loop that runs episodes: lockstep episodes of a batched vector env under a policy.

Training (collection with exploration, replay and PPO rollouts), evaluation, the figures and
``sparsepolicy simulate`` all run their episodes through :func:`run_episodes`; what differs
between them is the policy, what a hook does with each step, and whether states are recorded.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["Episodes", "Step", "run_episodes"]


@dataclass(frozen=True)
class Step:
    """One vector step, as the ``on_step`` hook sees it (arrays over the ``n`` sub-envs).

    ``steps`` counts the control steps each sub-env had taken before this one; ``alive`` marks
    the sub-envs still in their episode (the others' entries are meaningless).
    """

    obs: np.ndarray
    action: np.ndarray
    reward: np.ndarray
    next_obs: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    alive: np.ndarray
    steps: np.ndarray
    info: dict[str, Any]


@dataclass(frozen=True)
class Episodes:
    """Per-episode results ``(n,)``: ``returns``, mean ``c1`` and ``alpha_c2`` per control step,
    ``steps`` and ``blowup`` (terminated before the time limit), and the parameters ``mu``
    ``(n, P)``; with ``record``, the states ``(T + 1, n, Nx)`` (initial state first) and the
    actions ``(T, n, act_dim)``."""

    mu: np.ndarray
    returns: np.ndarray
    c1: np.ndarray
    alpha_c2: np.ndarray
    steps: np.ndarray
    blowup: np.ndarray
    states: np.ndarray | None = None
    actions: np.ndarray | None = None


def run_episodes(
    env,
    policy: Callable[[np.ndarray], np.ndarray],
    seed: int | Sequence[int],
    mu: np.ndarray | None = None,
    on_step: Callable[[Step], None] | None = None,
    record: bool = False,
) -> Episodes:
    """Reset ``env`` and run one episode in every sub-env, in lockstep, until all have ended.

    Args:
        env: A ``ParametricPDEVectorEnv`` with ``autoreset_mode="Disabled"``.
        policy: ``(n, obs_dim) float32 -> (n, act_dim)`` actions in ``[-1, 1]``.
        seed: Reset seed (sub-env ``i`` gets ``seed + i``), or one per sub-env.
        mu: Parameters ``(n, P)`` (``None``: drawn from the training grid).
        on_step: Called after every vector step (training stores transitions and learns here).
        record: Keep the states and actions (figures, ``simulate``).

    Returns:
        The episodes' results.
    """
    obs, info = env.reset(seed=seed, options=None if mu is None else {"mu": mu})
    n, episode_mu = env.num_envs, info["mu"]
    alive = np.ones(n, dtype=bool)
    ret, c1, c2, steps = (np.zeros(n) for _ in range(4))
    blowup = np.zeros(n, dtype=bool)
    states, actions = ([info["state"]], []) if record else (None, None)
    while alive.any():
        action = np.asarray(policy(obs), np.float32)
        next_obs, reward, terminated, truncated, info = env.step(action)
        if on_step is not None:
            on_step(Step(obs, action, reward, next_obs, terminated, truncated, alive, steps, info))
        ret += np.where(alive, reward, 0.0)
        c1 += np.where(alive, info["state_cost"], 0.0)
        c2 += np.where(alive, info["action_cost"], 0.0)
        blowup |= alive & terminated
        steps = steps + alive  # a new array: a hook may keep the old one
        alive = alive & ~(terminated | truncated)
        obs = next_obs
        if record:
            states.append(info["state"])
            actions.append(action)
    alpha = env.pde.alpha
    return Episodes(
        mu=episode_mu,
        returns=ret,
        c1=c1 / steps,
        alpha_c2=alpha * c2 / steps,
        steps=steps,
        blowup=blowup,
        states=None if states is None else np.stack(states),
        actions=None if actions is None else np.stack(actions),
    )
