"""The stages a run passes through besides collection: pruning the law to a term budget, and
distilling a network teacher into a sparse law (SINDy-RL's recipe).

Both read the agent's deterministic policy on its own states: one clean episode on every
training-grid parameter (:func:`on_policy_pairs`), and both write their report into the run
directory (``pruning.json``, ``distillation.json``). The training loop calls them between
rounds, so a checkpoint never holds a half-done stage.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from sparsepolicy.experiments.build import dictionary_library, on_cpu
from sparsepolicy.experiments.config import AGENTS, TrainConfig
from sparsepolicy.experiments.evaluate import on_policy_observations
from sparsepolicy.experiments.runs import write_json
from sparsepolicy.policies import distill_policy, prune, save_actor

__all__ = ["distill_stage", "on_policy_pairs", "prune_stage"]


def on_policy_pairs(
    config: TrainConfig, pde, policy: Callable[[np.ndarray], np.ndarray]
) -> tuple[np.ndarray, np.ndarray]:
    """(observation, action) pairs ``(N, obs_dim)``, ``(N, act_dim)`` of a deterministic
    ``policy``, one clean episode on every training-grid parameter of ``pde``."""
    grid = pde.parameters.grid_points()
    return on_policy_observations(config.pde_entry.env_id, policy, grid, config.max_episode_steps)


def prune_stage(agent, config: TrainConfig, pde, run_dir: Path, budget: int, episode: int) -> None:
    """Keep ``budget`` terms of the agent's actor (per ``prune.per``), chosen as
    ``prune_selection`` says on its own on-policy states, and fix the mask in the actor and its
    copies (the target actor too).

    ``run_dir/pruning.json`` reports each step so far: the budget, the terms before and after,
    and each kept term's contribution (before the step); its top level is the last step, and a
    step redone after a crash replaces its record.

    Args:
        agent: The run's agent, with a sparse polynomial actor.
        config: The run's config.
        pde: Its PDE.
        run_dir: The run directory.
        budget: Terms to keep.
        episode: Episodes done when the step is taken (the step's key in ``pruning.json``).
    """
    observations, _ = on_policy_pairs(config, pde, agent.act)
    with agent.test_mode():
        actor = on_cpu(agent.actor)  # the analysis runs on the CPU
        before = actor.active_terms().count
        states = torch.as_tensor(observations)[:, : actor.obs_dim]  # the actor's view
        selection = config.prune_selection
        contributions = prune(actor, states, budget, config.prune.per, selection)
        if actor is not agent.actor:
            agent.actor.load_state_dict(actor.state_dict())
        agent.fix_actor_mask(actor.dictionary.mask)
    keep = actor.dictionary.mask
    names = actor.library.feature_names()
    step = {
        "episode": episode,
        "terms": budget,
        "per": config.prune.per,
        "selection": selection,
        "active_before": before,
        "active_after": actor.active_terms().count,
        "states": len(observations),
        "contributions": {
            law: {names[f]: float(contributions[f, j]) for f in np.flatnonzero(keep[:, j])}
            for j, law in enumerate(actor.law_names)
        },
    }
    path = run_dir / "pruning.json"
    earlier = json.loads(path.read_text())["steps"] if path.exists() else []
    steps = [s for s in earlier if s["episode"] < episode] + [step]
    write_json(path, {**step, "steps": steps})


def distill_stage(agent, config: TrainConfig, pde, run_dir: Path) -> torch.nn.Module:
    """Fit the trained (teacher) policy with a sparse polynomial law, one per actuator, with
    the agent's ``distill`` method, on the teacher's deterministic rollouts on every
    training-grid parameter.

    The teacher is kept as ``teacher.safetensors`` and the fit report as
    ``distillation.json``; the returned law is the run's policy from then on.

    Returns:
        The law (a sparse polynomial actor).
    """
    observations, actions = on_policy_pairs(config, pde, agent.act)
    save_actor(agent.actor, run_dir / "teacher.safetensors")
    library = dictionary_library(pde, agent.obs_dim, config.degree, config.parameter_degree)
    method = AGENTS[config.agent].distill
    law, report = distill_policy(observations, actions, library, method, seed=config.seed)
    write_json(run_dir / "distillation.json", report.to_dict())
    return law
