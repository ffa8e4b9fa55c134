"""The evaluation protocol of the contract (docs/contract.md): fixed sets, clean and noisy.

Interpolation parameters are drawn inside the training box off the grid, extrapolation
parameters inside the full range outside the box, both with fixed seeds, so every method is
scored on the same parameters and initial conditions (the reset seeds are fixed too). A third,
*validation* set lies inside the training box off the grid with a seed of its own: model
selection (the run's selected actor) uses it and never the two test sets. Policies act
deterministically (no exploration noise, deterministic L0 gates).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from sparsepolicy.envs import local_actor_layout, make_vec, pde_entry, require_valid_definition
from sparsepolicy.experiments.config import AGENTS, TrainConfig, read_run_config
from sparsepolicy.experiments.rollout import Step, run_episodes
from sparsepolicy.policies import LocalPolynomialActor, load_actor

__all__ = [
    "EVAL_SEED",
    "POLICY_FILES",
    "VALIDATION_SEED",
    "evaluate_policy",
    "evaluate_run",
    "evaluation_plan",
    "evaluation_sets",
    "load_run_policy",
    "on_policy_observations",
    "run_policy",
    "same_actors",
    "selected_episode",
    "zero_action_rows",
]

#: Seed of the test parameter sets and of every evaluation reset.
EVAL_SEED = 12345
#: Seed of the validation parameter set (model selection).
VALIDATION_SEED = EVAL_SEED + 2
#: A run's saved policies: the last one, and the one selected on the validation set.
POLICY_FILES = {"final": "actor.safetensors", "selected": "actor_selected.safetensors"}


def evaluation_sets(parameters, n: int, n_validation: int = 0) -> dict[str, np.ndarray]:
    """``{"interpolation": (n, P), "extrapolation": (n, P)}`` with the fixed seeds, and
    ``"validation": (n_validation, P)`` if ``n_validation`` (inside the training box, off the
    grid, drawn with its own seed)."""
    sets = {
        "interpolation": parameters.sample_interpolation(n, seed=EVAL_SEED),
        "extrapolation": parameters.sample_extrapolation(n, seed=EVAL_SEED + 1),
    }
    if n_validation:
        sets["validation"] = parameters.sample_interpolation(n_validation, seed=VALIDATION_SEED)
    return sets


def evaluation_plan(parameters, config: TrainConfig) -> list[tuple[str, np.ndarray, float]]:
    """``(set, mu (n, P), sensor_noise)`` of one evaluation under ``config``: the validation set
    clean (what selection reads), then each test set clean and with ``eval_noise``."""
    sets = evaluation_sets(parameters, config.eval_episodes, config.validation_episodes)
    plan = [("validation", sets.pop("validation"), 0.0)]
    for set_name, mu in sets.items():
        plan += [(set_name, mu, 0.0), (set_name, mu, config.eval_noise)]
    return plan


def run_policy(
    env_id: str,
    policy: Callable[[np.ndarray], np.ndarray],
    mu: np.ndarray,
    sensor_noise: float = 0.0,
    max_episode_steps: int | None = None,
    seed: int = EVAL_SEED,
) -> dict[str, np.ndarray]:
    """One deterministic episode per parameter row, all in one batched vector env.

    Args:
        env_id: Registered env id.
        policy: ``(n, obs_dim) float32 -> (n, act_dim)`` actions in ``[-1, 1]``.
        mu: Parameters ``(n, P)``.
        sensor_noise: Sensor-noise std.
        max_episode_steps: Episode length (PDE default if ``None``).
        seed: Reset seed (sub-env ``i`` gets ``seed + i``).

    Returns:
        Per-episode ``return``, mean ``c1``, mean ``alpha_c2`` (each ``(n,)``) and ``blowup``.
    """
    env = make_vec(
        env_id,
        mu.shape[0],
        sensor_noise=sensor_noise,
        autoreset_mode="Disabled",
        max_episode_steps=max_episode_steps,
    )
    episodes = run_episodes(env, policy, seed=seed, mu=mu)
    return {
        "return": episodes.returns,
        "c1": episodes.c1,
        "alpha_c2": episodes.alpha_c2,
        "blowup": episodes.blowup,
    }


def on_policy_observations(
    env_id: str,
    policy: Callable[[np.ndarray], np.ndarray],
    mu: np.ndarray,
    max_episode_steps: int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Every (observation, action) pair of one clean deterministic episode per parameter row
    (:func:`run_policy`): the states the policy's own closed loop visits.

    Returns:
        ``(N, obs_dim)`` observations and ``(N, act_dim)`` actions.
    """
    observations, actions = [], []

    def recording_policy(obs: np.ndarray) -> np.ndarray:
        action = policy(obs)
        observations.append(obs)
        actions.append(action)
        return action

    run_policy(env_id, recording_policy, mu, 0.0, max_episode_steps)
    return np.concatenate(observations), np.concatenate(actions)


def evaluate_policy(
    env_id: str,
    policy: Callable[[np.ndarray], np.ndarray],
    plan: Sequence[tuple[str, np.ndarray, float]],
    max_episode_steps: int | None = None,
    on_step: Callable[[Step], None] | None = None,
) -> list[dict[str, Any]]:
    """Run ``policy`` on every entry of an :func:`evaluation_plan`, all entries in one batched
    vector env: entry ``(set, mu, noise)``'s episode ``i`` is seeded ``EVAL_SEED + i`` and read
    with that entry's sensor noise, so each row is the episode :func:`run_policy` gives the
    entry alone (the env's rows never interact), at the cost of one batch instead of one per
    entry. ``on_step`` is called after every control step of the batch (a progress display).

    Returns:
        One row per episode: ``{set, noise, index, mu, return, c1, alpha_c2, blowup}``.
    """
    labels = [(set_name, noise, i) for set_name, m, noise in plan for i in range(len(m))]
    mu = np.concatenate([m for _, m, _ in plan])
    env = make_vec(
        env_id,
        len(mu),
        sensor_noise=np.array([noise for _, noise, _ in labels], dtype=np.float64),
        autoreset_mode="Disabled",
        max_episode_steps=max_episode_steps,
    )
    seeds = [EVAL_SEED + i for _, _, i in labels]
    episodes = run_episodes(env, policy, seed=seeds, mu=mu, on_step=on_step)
    rows = []
    for row, (set_name, noise, i) in enumerate(labels):
        rows.append(
            {
                "set": set_name,
                "noise": noise,
                "index": i,
                "mu": " ".join(f"{m:.6g}" for m in mu[row]),
                "return": float(episodes.returns[row]),
                "c1": float(episodes.c1[row]),
                "alpha_c2": float(episodes.alpha_c2[row]),
                "blowup": int(episodes.blowup[row]),
            }
        )
    return rows


def zero_action_rows(config: TrainConfig) -> list[dict[str, Any]]:
    """The zero action (the uncontrolled PDE) on the evaluation plan of ``config``: the
    reference row that gives every c1 its scale."""
    pde = config.pde_entry.pde

    def zero(obs: np.ndarray) -> np.ndarray:
        return np.zeros((obs.shape[0], pde.n_actuators), np.float32)

    plan = evaluation_plan(pde.parameters, config)
    return evaluate_policy(config.pde_entry.env_id, zero, plan, config.max_episode_steps)


def selected_episode(eval_rows: Sequence[dict[str, Any]], config: TrainConfig) -> int | None:
    """The evaluation episode with the best mean clean validation return (the earliest of
    ties), from a run's ``eval.csv`` rows; ``None`` before the first evaluation. For distilled
    agents the last evaluation: their earlier evaluations are of the teacher, not the law. A
    pruned run selects among the evaluations after its last pruning step (of the law at its
    final budget) only."""
    schedule = config.prune_schedule
    first = schedule[-1][0] * config.num_envs + 1 if schedule else 0
    scores: dict[int, list[float]] = {}
    for r in eval_rows:
        if r["set"] == "validation" and float(r["noise"]) == 0.0 and int(r["episode"]) >= first:
            scores.setdefault(int(r["episode"]), []).append(float(r["return"]))
    if not scores:
        return None
    if AGENTS[config.agent].distill:
        return max(scores)
    return max(sorted(scores), key=lambda e: np.mean(scores[e]))


def load_run_policy(run_dir, which: str = "final"):
    """A saved actor of a run and its config: ``(policy, actor, config)``.

    Args:
        run_dir: The run directory.
        which: ``"final"`` (the last actor) or ``"selected"`` (best on the validation set).

    ``policy`` maps full env observations ``(n, obs_dim)`` to deterministic actions, hiding
    ``mu`` from agents that do not observe it.
    """
    if which not in POLICY_FILES:
        raise ValueError(f"which must be one of {sorted(POLICY_FILES)}; got {which!r}")
    run_dir = Path(run_dir)
    config, actor_path = read_run_config(run_dir), run_dir / POLICY_FILES[which]
    if not actor_path.is_file():
        raise ValueError(
            f"{run_dir} has no saved {which} actor ({POLICY_FILES[which]}; train first)"
        )
    actor = load_actor(actor_path).eval()
    n_seen = None if AGENTS[config.agent].observe_mu else actor.obs_dim
    return _policy_of(actor, n_seen), actor, config


def _policy_of(actor: torch.nn.Module, n_seen: int | None = None):
    """``actor`` as a deterministic numpy policy on full env observations ``(n, obs_dim)``,
    reading only their first ``n_seen`` columns if given (an agent that does not observe
    ``mu``)."""
    dtype = next(actor.parameters()).dtype

    @torch.no_grad()
    def policy(obs: np.ndarray) -> np.ndarray:
        x = torch.as_tensor(obs if n_seen is None else obs[:, :n_seen], dtype=dtype)
        return actor(x).numpy().astype(np.float32)

    return policy


def evaluate_run(
    run_dir,
    n: int | None = None,
    which: str = "final",
    mu: np.ndarray | None = None,
    env: str | None = None,
    on_step: Callable[[Step], None] | None = None,
) -> list[dict]:
    """Evaluate a run's final or selected actor on the protocol's sets, or at parameters of
    your choice, on its own PDE or, for a shared law, zero-shot on another of its family.

    Args:
        run_dir: The run directory.
        n: Parameters per test set (default: the run's ``eval_episodes``).
        which: ``"final"`` or ``"selected"``.
        mu: ``(n, P)`` physical parameters (inside the PDE's full range) to evaluate at instead
            of the protocol's sets: rows of set ``"custom"``, clean and with the run's sensor
            noise.
        env: Another registered PDE to apply the run's shared law to (its layout must match:
            :func:`transferred_policy`); the protocol is then that PDE's, with the run's
            other settings.

    Returns:
        Rows ``{trained_on, env, set, noise, index, mu, return, c1, alpha_c2, blowup}``
        (validation, then the test sets clean and noisy; or the custom set clean and noisy):
        the PDE the run trained on and the one evaluated.

    Raises:
        ValueError: ``env`` is given for a run without a shared law, or one whose window or
            local parameters ``env`` does not have (before any rollout).
        on_step: Called after every control step (:func:`evaluate_policy`).
    """
    policy, actor, config = load_run_policy(run_dir, which)
    trained_on = config.env
    if env is not None and pde_entry(env).name != trained_on:
        policy, config = transferred_policy(actor, config, env)
    if n is not None:
        config = TrainConfig.from_dict({"eval_episodes": n}, config)
    require_valid_definition(config.pde_entry.pde)  # a user's PDE may have changed since
    parameters = config.pde_entry.pde.parameters
    if mu is None:
        plan = evaluation_plan(parameters, config)
    else:
        if not len(mu):
            raise ValueError("mu must hold at least one parameter vector")
        mu = np.stack([parameters.validate(row) for row in mu])
        plan = [("custom", mu, 0.0), ("custom", mu, config.eval_noise)]
    steps = config.max_episode_steps
    rows = evaluate_policy(config.pde_entry.env_id, policy, plan, steps, on_step)
    return [{"trained_on": trained_on, "env": config.env, **r} for r in rows]


def same_actors(run_dir) -> bool:
    """Whether a run's final and selected actors are one actor (the last evaluation was the
    best): the same tensors in both files, so evaluating both would repeat every episode."""
    paths = [Path(run_dir) / POLICY_FILES[which] for which in ("final", "selected")]
    if not all(p.is_file() for p in paths):
        return False
    final, selected = (load_actor(p).state_dict() for p in paths)
    return final.keys() == selected.keys() and all(
        torch.equal(final[k], selected[k]) for k in final
    )


def transferred_policy(
    actor: torch.nn.Module, config: TrainConfig, env: str
) -> tuple[Callable[[np.ndarray], np.ndarray], TrainConfig]:
    """A run's shared law on the PDE ``env`` of the same family: the law rebuilt on ``env``'s
    local layout with the same coefficients (``LocalPolynomialActor.on_layout``), and the
    run's config with ``env`` in place of its PDE.

    Raises:
        ValueError: The run's law is one per actuator (it is tied to its PDE's actuators), or
            ``env`` lacks its window or local parameters, named.
    """
    if not isinstance(actor, LocalPolynomialActor):
        raise ValueError(
            f"the {config.agent} run's law is {type(actor).__name__}, one per actuator of "
            f"{config.env}'s {config.pde_entry.pde.n_actuators}; only a shared law "
            "(l0-local-*, l1-local-*) acts on another domain"
        )
    target = pde_entry(env)
    layout = local_actor_layout(target.pde, len(actor.window_names))
    try:
        law = actor.on_layout(layout)
    except ValueError as err:
        raise ValueError(f"{config.env} -> {target.name}: {err}") from err
    config = TrainConfig.from_dict(
        {"env": target.name, "local_window": len(layout["window_names"])}, config
    )
    return _policy_of(law), config
