"""Training runs: collection from the batched vector env, the agent's updates, evaluation and
model selection, logs, checkpoints, resume.

A run is a sequence of *rounds*: ``num_envs`` episodes collected in lockstep (random actions
during warm-up, the behaviour policy after), then the learning of the round (the gradient steps
of the schedule, or PPO's epochs). How the learner treats the time limit is the config's
``time_limit`` (the env always reports a truncation). Every ``eval_every`` episodes the policy is
evaluated on the validation and test sets; the actor with the best validation return is kept as
``actor_selected.safetensors`` beside the final one. With ``prune.terms`` a polynomial actor is
pruned to that term budget before the round at ``prune.at_episode`` and fine-tuned for the rest
of the run (``prune_run`` does the same to a finished run, into a new directory). Checkpoints
are taken between rounds and hold everything the next round depends on (networks, optimisers,
replay buffer, every RNG state), so a resumed run continues exactly as an uninterrupted one
would: its files are bit-identical (tested).
"""

from __future__ import annotations

import copy
import json
import shutil
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from sparsepolicy._atomic import atomic_write_text
from sparsepolicy._hardware import resolve_precision
from sparsepolicy.agents import ALGORITHMS, OFF_POLICY, ReplayBuffer, Rollout
from sparsepolicy.envs import check_device, local_actor_layout, make_vec, observation_names
from sparsepolicy.experiments import provenance
from sparsepolicy.experiments.config import (
    AGENTS,
    DICTIONARY_ACTORS,
    PruneConfig,
    TrainConfig,
    read_run_config,
)
from sparsepolicy.experiments.evaluate import (
    POLICY_FILES,
    evaluate_policy,
    evaluation_plan,
    on_policy_observations,
    selected_episode,
)
from sparsepolicy.experiments.rollout import Step, run_episodes
from sparsepolicy.experiments.runs import (
    CsvLog,
    clear_run,
    load_checkpoint,
    read_train_seconds,
    run_lock,
    save_checkpoint,
    write_json,
    write_train_seconds,
)
from sparsepolicy.policies import (
    PolynomialLibrary,
    distill_policy,
    make_actor,
    prune,
    save_actor,
)
from sparsepolicy.policies.distill import require_method

__all__ = [
    "METRICS",
    "build_agent",
    "default_fine_tuning_episodes",
    "prune_run",
    "pruned_config",
    "train",
]

METRICS = [
    "episode",
    "round",
    "return",
    "c1",
    "alpha_c2",
    "active_terms",
    "critic_loss",
    "actor_loss",
    "q_mean",
    "target_mean",
    "saturation",
    "updates",
    "env_steps",
]
#: What a checkpoint holds.
CHECKPOINT_KEYS = ("round", "agent", "buffer", "numpy_rng", "torch_rng", "config")
#: Means over the round's updates written to ``metrics.csv`` (empty when there were none).
UPDATE_METRICS = ("critic_loss", "actor_loss", "q_mean", "target_mean")
#: Fraction of executed action components with ``|a|`` at least this (clipped or saturated).
SATURATED = 0.99
EVAL_COLUMNS = ["episode", "set", "noise", "index", "mu", "return", "c1", "alpha_c2", "blowup"]


def dictionary_library(
    pde, obs_dim: int, degree: int, parameter_degree: int | None = None
) -> PolynomialLibrary:
    """The per-actuator polynomial library on the first ``obs_dim`` observation columns (the
    sensors, then the observed parameters), with the parameters' degree capped at
    ``parameter_degree``."""
    names = observation_names(pde)[:obs_dim]
    return PolynomialLibrary(
        obs_dim,
        degree=degree,
        input_names=names,
        parameter_inputs=range(pde.n_sensors, obs_dim),
        parameter_degree=parameter_degree,
    )


def build_agent(config: TrainConfig, pde):
    """The agent of ``config.agent`` for ``pde`` (TD3, DDPG, SAC or PPO), seeded by
    ``config.seed``."""
    spec = AGENTS[config.agent]
    names = observation_names(pde)
    seen = list(range(len(names))) if spec["observe_mu"] else list(range(pde.n_sensors))
    obs_dim, act_dim = len(seen), pde.n_actuators
    hyper = config.algorithm_config
    torch.manual_seed(config.seed)
    if spec["actor"] == "mlp":
        actor = make_actor(
            "mlp",
            obs_dim=obs_dim,
            act_dim=act_dim,
            hidden_sizes=hyper.actor_hidden,
            normalize_inputs=getattr(hyper, "normalize", False),
            init_bound=spec.get("init_bound"),
            # TD3 and DDPG set it ("auto": bf16 with AMX); SAC and PPO keep fp32
            precision=resolve_precision(getattr(hyper, "actor_precision", "float32")),
        )
    else:  # a sparse dictionary: one law per actuator, or one shared by all (local)
        degrees = {"degree": config.degree, "parameter_degree": config.parameter_degree}
        if spec["actor"] == "local_polynomial":
            laws = {**local_actor_layout(pde, config.window), **degrees}
        else:
            laws = {"library": dictionary_library(pde, obs_dim, **degrees)}
        actor = make_actor(
            spec["actor"],
            obs_dim=obs_dim,
            act_dim=act_dim,
            **laws,
            sparsity=spec["sparsity"],
            l0_penalty=config.l0_penalty,
            l1_penalty=config.l1_penalty,
        )
    indices = None if spec["observe_mu"] else seen
    agent_cls, _ = ALGORITHMS[config.algorithm]
    return agent_cls(
        actor,
        obs_dim,
        act_dim,
        hyper,
        seed=config.seed,
        observation_indices=indices,
        time_feature=config.learner_time_limit == "time-to-go",
    )


def on_cpu(module: torch.nn.Module) -> torch.nn.Module:
    """``module`` itself on the CPU, else a CPU copy of it: the laws' analysis (equations,
    pruning) runs on the CPU whatever device the agent learns on."""
    on_device = any(p.device.type != "cpu" for p in module.parameters())
    return copy.deepcopy(module).cpu() if on_device else module


def _device_rng_state(device: torch.device) -> dict[str, torch.Tensor]:
    """``{"device_rng": state}`` of the global generator of an accelerator (the gates draw
    their noise there), or nothing on the CPU (``torch_rng`` is that)."""
    if device.type == "cuda":
        return {"device_rng": torch.cuda.get_rng_state(device)}
    if device.type == "mps":
        return {"device_rng": torch.mps.get_rng_state()}
    return {}


def _set_device_rng_state(device: torch.device, state: dict[str, Any]) -> None:
    if "device_rng" not in state:
        return
    if device.type == "cuda":
        torch.cuda.set_rng_state(state["device_rng"], device)
    elif device.type == "mps":
        torch.mps.set_rng_state(state["device_rng"])


class _Run:
    """State of one training run (what a checkpoint holds, plus the open logs)."""

    def __init__(self, config: TrainConfig, run_dir: Path):
        self.config, self.dir = config, run_dir
        env_id = config.pde_entry.env_id
        self.env = make_vec(
            env_id,
            config.num_envs,
            autoreset_mode="Disabled",
            max_episode_steps=config.max_episode_steps,
            device=config.env_device,
        )
        self.pde = self.env.pde
        self.agent = build_agent(config, self.pde).to(check_device(config.device))
        self.time_limit = config.learner_time_limit
        self.horizon = self.env.control.max_episode_steps
        self.buffer = ReplayBuffer(
            self.env.control.obs_dim + self.agent.time_feature,
            self.pde.n_actuators,
            config.buffer_size,
        )
        self.rng = np.random.default_rng(config.seed)
        self.round = 0
        self.metrics = CsvLog(run_dir / "metrics.csv", METRICS)
        self.evals = CsvLog(run_dir / "eval.csv", EVAL_COLUMNS)
        self.eval_plan = evaluation_plan(self.pde.parameters, config)
        self.distilled: torch.nn.Module | None = None

    @property
    def episodes_done(self) -> int:
        return self.round * self.config.num_envs

    # ------------------------------------------------------------------------- checkpoint
    def checkpoint(self) -> None:
        save_checkpoint(
            self.dir / "checkpoint.pt",
            {  # the keys of CHECKPOINT_KEYS
                "round": self.round,
                "agent": self.agent.state_dict(),
                "buffer": {k: torch.from_numpy(v) for k, v in self.buffer.state_dict().items()},
                "numpy_rng": self.rng.bit_generator.state,
                "torch_rng": torch.get_rng_state(),
                **_device_rng_state(self.agent.device),
                "config": self.config.to_dict(),
            },
        )

    def restore(self, source: tuple[Path, TrainConfig] | None = None) -> None:
        """Load ``checkpoint.pt`` of this run, or with ``source = (run_dir, config)`` the final
        checkpoint of that finished run, which this run continues (``prune_run``)."""
        path = (self.dir if source is None else source[0]) / "checkpoint.pt"
        source_config = None if source is None else source[1]
        state = load_checkpoint(path)
        missing = sorted(set(CHECKPOINT_KEYS) - set(state))
        if missing:
            raise ValueError(f"{path} is not a training checkpoint: it lacks {missing}")
        # compared as configs, so a field added since (with its default) is no difference
        if TrainConfig.from_dict(state["config"]) != (source_config or self.config):
            raise ValueError(f"checkpoint {path} was written with a different config")
        if source_config is not None and state["round"] != source_config.rounds:
            raise ValueError(
                f"{path}: the source run is not finished (round {state['round']!r} of "
                f"{source_config.rounds}); resume it first"
            )
        rounds = self.config.rounds
        if not isinstance(state["round"], int) or not 1 <= state["round"] <= rounds:
            raise ValueError(
                f"{path}: round {state['round']!r} is not a round of this run (1..{rounds})"
            )
        self.round = int(state["round"])
        self.agent.load_state_dict(state["agent"])
        self.buffer.load_state_dict({k: v.numpy() for k, v in state["buffer"].items()})
        self.rng.bit_generator.state = state["numpy_rng"]
        torch.set_rng_state(state["torch_rng"])
        _set_device_rng_state(self.agent.device, state)
        # Rows written after the checkpoint will be written again, identically.
        self.metrics.truncate_after("episode", self.episodes_done)
        self.evals.truncate_after("episode", self.episodes_done)

    # ---------------------------------------------------------------------------- rounds
    def collect(self) -> dict[str, float]:
        """One round of ``num_envs`` lockstep episodes, then the round's learning.

        Off-policy agents store the transitions in the replay buffer and take the schedule's
        gradient steps; on-policy agents (PPO) learn from the round's rollout itself. Under a
        finite horizon (``time_limit`` "terminal" or "time-to-go") the learner is told that the
        time limit ends the episode; under "time-to-go" its observations carry the fraction of
        the episode left as one more column (the actor ignores it).
        """
        cfg, n = self.config, self.config.num_envs
        on_policy = cfg.algorithm not in OFF_POLICY
        warmup = not on_policy and self.episodes_done < cfg.warmup_episodes
        normalize = getattr(cfg.algorithm_config, "normalize", False)
        if normalize and not warmup and not self.agent.normalization_fitted:
            size = len(self.buffer)
            self.agent.fit_normalization(self.buffer.obs[:size], self.buffer.reward[:size])
        updates: list[dict[str, float]] = []
        rollout: list[tuple[np.ndarray, ...]] = []
        behaviour: dict[str, np.ndarray] = {}  # PPO: the unclipped sample and its log-density
        taken = np.zeros(n)  # control steps each sub-env has taken
        saturated = np.zeros(n)

        def act(obs: np.ndarray) -> np.ndarray:
            if warmup:
                return self.rng.uniform(-1, 1, (n, self.pde.n_actuators)).astype(np.float32)
            seen = self._learner_obs(obs, taken)
            if on_policy:
                behaviour["sample"], behaviour["log_prob"] = self.agent.explore(seen, self.rng)
                return np.clip(behaviour["sample"], -1.0, 1.0)
            return self.agent.act(seen, self.rng)

        def learn_from(step: Step) -> None:
            ended = step.terminated | step.truncated
            # What the learner takes as the episode's end (no bootstrap from next_obs).
            terminal = step.terminated if self.time_limit == "bootstrap" else ended
            seen = self._learner_obs(step.obs, step.steps)
            seen_next = self._learner_obs(step.next_obs, step.steps + 1)
            if on_policy:
                sample, log_prob = behaviour["sample"], behaviour["log_prob"]
                rollout.append(
                    (seen, sample, log_prob, step.reward, seen_next, terminal, ended, step.alive)
                )
            else:
                rows = np.flatnonzero(step.alive)
                self.buffer.add(
                    seen[rows],
                    step.action[rows],
                    step.reward[rows],
                    seen_next[rows],
                    terminal[rows],
                )
            near_bound = (np.abs(step.action) >= SATURATED).mean(axis=1)
            saturated[:] += np.where(step.alive, near_bound, 0.0)
            taken[:] = step.steps + step.alive
            if cfg.schedule == "step" and not warmup and not on_policy:
                updates.extend(self._update() for _ in range(cfg.updates_per_step))

        seed = cfg.seed * 1_000_003 + self.round * n
        episodes = run_episodes(self.env, act, seed=seed, on_step=learn_from)
        if on_policy:
            columns = (np.stack(column) for column in zip(*rollout, strict=True))
            updates.append(self.agent.learn(Rollout(*columns)))
        elif cfg.schedule == "episode" and not warmup:
            updates += [self._update() for _ in range(cfg.updates_per_episode * n)]
        self.round += 1
        means = {
            k: float(np.mean([u[k] for u in updates if k in u]))
            for k in UPDATE_METRICS
            if any(k in u for u in updates)
        }
        return {
            "episode": self.episodes_done,
            "round": self.round,
            "return": float(episodes.returns.mean()),
            "c1": float(episodes.c1.mean()),
            "alpha_c2": float(episodes.alpha_c2.mean()),
            "active_terms": int(self.agent.actor.active_terms().count),
            **{k: means.get(k, "") for k in UPDATE_METRICS},
            "saturation": float(saturated.sum() / episodes.steps.sum()),
            "updates": self.agent.updates,
            "env_steps": int(episodes.steps.sum()),
        }

    def _learner_obs(self, obs: np.ndarray, steps: np.ndarray) -> np.ndarray:
        """The observations as the learner stores them: with the time-to-go column
        ``(T - steps) / T`` appended under ``time_limit = "time-to-go"``."""
        if not self.agent.time_feature:
            return obs
        left = ((self.horizon - steps) / self.horizon).astype(np.float32)
        return np.concatenate([obs, left[:, None]], axis=1)

    def _update(self) -> dict[str, float]:
        batch = self.buffer.sample(self.agent.config.batch_size, self.rng, self.agent.device)
        return self.agent.update(batch)

    def evaluate(self) -> list[dict[str, Any]]:
        """The protocol of SPEC section 4 on the current policy, then model selection: the
        actor is kept as ``actor_selected`` when its clean validation return is the best so far
        (validation only, never the test sets)."""
        rows = evaluate_policy(
            self.config.pde_entry.env_id, self.policy, self.eval_plan, self.config.max_episode_steps
        )
        rows = [{"episode": self.episodes_done, **r} for r in rows]
        self.evals.append(rows)
        if selected_episode(self.evals.read(), self.config) == self.episodes_done:
            self.write_policy("selected")
        return rows

    def policy(self, obs: np.ndarray) -> np.ndarray:
        """The run's deterministic policy: the agent's, or once distilled, the fitted law's."""
        if self.distilled is None:
            return self.agent.act(obs)
        with torch.no_grad():
            return self.distilled(torch.as_tensor(obs, dtype=torch.float32)).numpy()

    def on_policy_pairs(self) -> tuple[np.ndarray, np.ndarray]:
        """(observation, action) pairs ``(N, obs_dim)``, ``(N, act_dim)`` of the agent's
        deterministic policy, one clean episode on every training-grid parameter."""
        grid = self.pde.parameters.grid_points()
        env_id, steps = self.config.pde_entry.env_id, self.config.max_episode_steps
        return on_policy_observations(env_id, self.agent.act, grid, steps)

    def continue_l0_penalty(self) -> None:
        """Set the actor's L0 penalty for this round (``TrainConfig.l0_penalty_at``): a
        function of the episodes done, so a resumed run continues the schedule exactly."""
        if self.config.l0_penalty_growth != 1.0 and not self.agent.actor.is_pruned:
            penalty = self.config.l0_penalty_at(self.episodes_done)
            self.agent.actor.dictionary.l0_penalty = penalty

    def prune(self, budget: int) -> None:
        """Keep ``budget`` terms of the actor (per ``prune.per``), chosen as
        ``prune.selection`` says on its own on-policy states (``on_policy_pairs``), and fix the
        mask in the actor and its copies. ``pruning.json`` reports each step so far: the
        budget, the terms before and after, and each kept term's contribution (before the
        step); its top level is the last step."""
        cfg = self.config.prune
        observations, _ = self.on_policy_pairs()
        with self.agent.test_mode():
            actor = on_cpu(self.agent.actor)  # the analysis runs on the CPU
            before = actor.active_terms().count
            states = torch.as_tensor(observations)[:, : actor.obs_dim]  # the actor's view
            selection = self.config.prune_selection
            contributions = prune(actor, states, budget, cfg.per, selection)
            if actor is not self.agent.actor:
                self.agent.actor.load_state_dict(actor.state_dict())
            self.agent.fix_actor_mask(actor.dictionary.mask)  # the target actor too
        keep = actor.dictionary.mask
        names = actor.library.feature_names()
        step = {
            "episode": self.episodes_done,
            "terms": budget,
            "per": cfg.per,
            "selection": selection,
            "active_before": before,
            "active_after": actor.active_terms().count,
            "states": len(observations),
            "contributions": {
                law: {names[f]: float(contributions[f, j]) for f in np.flatnonzero(keep[:, j])}
                for j, law in enumerate(actor.law_names)
            },
        }
        path = self.dir / "pruning.json"
        # a step redone after a crash replaces its record
        earlier = json.loads(path.read_text())["steps"] if path.exists() else []
        steps = [s for s in earlier if s["episode"] < self.episodes_done] + [step]
        write_json(path, {**step, "steps": steps})

    def distill(self) -> int:
        """Fit the trained (teacher) policy with a sparse polynomial law (SINDy-RL's recipe).

        Deterministic teacher rollouts on every training-grid parameter give the (observation,
        action) pairs; ``distill_policy`` fits one law per actuator with the agent's ``distill``
        method. The teacher is kept as ``teacher.safetensors``, the fit report as
        ``distillation.json``; from then on the run's policy (final evaluation,
        ``actor.safetensors``, ``equations.txt``) is the law.

        Returns:
            The law's active-term count.
        """
        spec, pde = AGENTS[self.config.agent], self.pde
        if not spec["observe_mu"]:
            raise ValueError("distillation needs a teacher that observes mu")
        observations, actions = self.on_policy_pairs()
        save_actor(self.agent.actor, self.dir / "teacher.safetensors")
        library = dictionary_library(
            pde, self.agent.obs_dim, self.config.degree, self.config.parameter_degree
        )
        law, report = distill_policy(
            observations,
            actions,
            library,
            spec["distill"],
            seed=self.config.seed,
        )
        write_json(self.dir / "distillation.json", report.to_dict())
        self.distilled = law
        return int(law.active_terms().count)

    def write_policy(self, which: str = "final") -> None:
        """Save the run's current policy as its ``final`` or ``selected`` actor (and, for a
        polynomial law, ``equations.txt`` / ``equations_selected.txt``)."""
        actor = on_cpu(self.agent.actor if self.distilled is None else self.distilled)
        path = self.dir / POLICY_FILES[which]
        save_actor(actor, path)
        if hasattr(actor, "equations"):
            scales = self.pde.parameters.physical_scales
            name = "equations.txt" if which == "final" else f"equations_{which}.txt"
            atomic_write_text(self.dir / name, str(actor.equations(physical=scales)) + "\n")


def train(
    config: TrainConfig,
    run_dir: str | Path,
    resume: bool = False,
    on_round: Callable[[dict[str, Any]], None] | None = None,
    stop_after_rounds: int | None = None,
    overwrite: bool = False,
    strict_provenance: bool = False,
    source: str | Path | None = None,
) -> Path:
    """Train (or resume) one run in ``run_dir``, owning the directory while it runs.

    Args:
        config: The run's configuration.
        run_dir: Output directory (created).
        resume: Continue from ``run_dir/checkpoint.pt`` (the config must match); without a
            checkpoint the run starts over from empty logs.
        on_round: Called with each round's metrics row (progress display).
        stop_after_rounds: Stop after this many rounds in this call (tests of resume).
        overwrite: Replace a run of another config (or a finished one) found in ``run_dir``.
        strict_provenance: Refuse to resume a run begun by other code (``provenance.json``;
            otherwise a warning).
        source: A finished run that this one continues from its final checkpoint (its logs are
            copied first); its config must be ``config`` up to ``episodes`` and ``prune``
            (``prune_run``).

    Returns:
        The run directory.

    Raises:
        RunDirectoryBusy: another process is writing ``run_dir``.
        ValueError: ``run_dir`` holds another run (and not ``overwrite``), or the run to resume
            has another config.
    """
    run_dir = Path(run_dir)
    torch.set_num_threads(1)
    origin = None if source is None else _source_run(config, Path(source))
    with run_lock(run_dir):
        resuming = _prepare(config, run_dir, resume, overwrite)
        if origin is not None and not resuming:
            for name in ("metrics.csv", "eval.csv"):
                shutil.copyfile(origin[0] / name, run_dir / name)
        hyper = config.algorithm_config
        precisions = (getattr(hyper, "critic_precision", ""), getattr(hyper, "actor_precision", ""))
        provenance.record(run_dir, resuming, strict_provenance, auto_precision="auto" in precisions)
        _train_rounds(config, run_dir, on_round, stop_after_rounds, origin)
    return run_dir


def _source_run(config: TrainConfig, source: Path) -> tuple[Path, TrainConfig]:
    """``(source, its config)`` after checking that ``config`` continues it: the same run up to
    ``episodes`` and ``prune``, with at least as many episodes."""
    stored = read_run_config(source)
    same = replace(config, episodes=stored.episodes, prune=stored.prune)
    if same != stored or config.episodes < stored.episodes:
        raise ValueError(f"{source} holds another run than the one {config.agent!r} continues")
    return source, stored


def prune_run(
    source: str | Path,
    run_dir: str | Path,
    terms: int,
    episodes: int,
    per: str = "actuator",
    selection: str = "auto",
    steps: int = 1,
    resume: bool = False,
    overwrite: bool = False,
    on_round: Callable[[dict[str, Any]], None] | None = None,
) -> Path:
    """Prune a finished run's actor to ``terms`` terms and fine-tune it into a new run.

    The new run is the run ``source`` would have been with ``episodes`` more episodes and
    ``prune = PruneConfig(terms, per, at_episode=source episodes, ...)``: it starts from the
    source's final checkpoint (actor, critics, optimisers, replay buffer, RNG states) and logs,
    prunes, and trains ``episodes`` more, with its own ``eval.csv``, selected and final actors,
    ``equations.txt``, ``pruning.json`` and checkpoints (so it resumes like any run).

    Args:
        source: A finished run of a polynomial agent, not pruned.
        run_dir: The new run's directory.
        terms: Term budget, >= 1.
        episodes: Fine-tuning episodes, >= 1.
        per: ``"actuator"`` or ``"total"``.
        selection: How the kept terms are chosen (``PruneConfig.selection``).
        steps: Pruning steps, halving the budget down to ``terms`` (``PruneConfig.steps``).
        resume: Continue an interrupted ``prune_run`` in ``run_dir``.
        overwrite: Replace another run found in ``run_dir``.
        on_round: Called with each round's metrics row.

    Raises:
        ValueError: The source is not a finished, unpruned polynomial run, or bad arguments.
    """
    source = Path(source)
    config = pruned_config(read_run_config(source), terms, episodes, per, selection, steps, source)
    resume = resume and (Path(run_dir) / "checkpoint.pt").exists()
    return train(
        config, run_dir, resume=resume, overwrite=overwrite, on_round=on_round, source=source
    )


def default_fine_tuning_episodes(config: TrainConfig) -> int:
    """Fine-tuning episodes of a pruned run: a quarter of ``config``'s rounds (at least one),
    in whole rounds (README, "Few-term laws")."""
    return max(1, round(config.rounds / 4)) * config.num_envs


def pruned_config(
    stored: TrainConfig,
    terms: int,
    episodes: int,
    per: str = "actuator",
    selection: str = "auto",
    steps: int = 1,
    source: Path | None = None,
) -> TrainConfig:
    """The config of ``prune_run``: ``stored`` with ``episodes`` more episodes, pruned to
    ``terms`` (``per``, in ``steps``) once its own episodes are done.

    Raises:
        ValueError: ``stored`` is not an unpruned polynomial run, or bad arguments (named).
    """
    source = source or f"run {stored.agent} seed {stored.seed}"
    if AGENTS[stored.agent]["actor"] not in DICTIONARY_ACTORS.values():
        raise ValueError(
            f"{source}: agent {stored.agent!r} has no sparse polynomial actor to prune "
            "(prune needs an l0-/l1-poly-* or l0-/l1-local-* run; a distilled law is pruned by its "
            "regressor)"
        )
    if stored.prune.terms:
        raise ValueError(
            f"{source} is pruned already (prune.terms={stored.prune.terms}); prune the run it "
            "came from"
        )
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes must be an integer >= 1, got {episodes!r}")
    if isinstance(terms, bool) or not isinstance(terms, int) or terms < 1:
        raise ValueError(f"terms must be an integer >= 1, got {terms!r}")
    return replace(
        stored,
        episodes=stored.episodes + episodes,
        prune=PruneConfig(terms, per, stored.episodes, selection, steps),
    )


def _prepare(config: TrainConfig, run_dir: Path, resume: bool, overwrite: bool) -> bool:
    """Check what ``run_dir`` holds against the request; clear it unless a checkpoint of this
    very run is resumed, so the logs never hold rows that no checkpoint accounts for.

    Returns:
        Whether a checkpoint is resumed.
    """
    method = AGENTS[config.agent].get("distill")
    if method is not None:
        try:  # before the teacher is trained, not after
            require_method(method)
        except ImportError as err:
            raise ValueError(f"agent {config.agent!r}: {err}") from err
    config_path, checkpoint = run_dir / "config.json", run_dir / "checkpoint.pt"
    stored = read_run_config(run_dir) if config_path.exists() else None
    if resume:
        if stored is None:
            raise ValueError(f"{run_dir} holds no run to resume (no config.json)")
        if stored != config:
            raise ValueError(f"{run_dir} holds a run with a different config; resume with its own")
    elif not overwrite:
        if stored is not None and stored != config:
            raise ValueError(
                f"{run_dir} holds another run ({stored.env}, {stored.agent}, seed "
                f"{stored.seed}); pick a new --out, or pass --overwrite to replace it"
            )
        if checkpoint.exists():
            raise ValueError(
                f"{run_dir} already holds a run; pass resume=True (--resume) or pick a new --out"
            )
    resuming = resume and checkpoint.exists()
    if not resuming:
        clear_run(run_dir)
    write_json(config_path, config.to_dict())
    return resuming


def _train_rounds(
    config: TrainConfig,
    run_dir: Path,
    on_round: Callable[[dict[str, Any]], None] | None,
    stop_after_rounds: int | None,
    source: tuple[Path, TrainConfig] | None = None,
) -> None:
    """The training loop: (prune,) collect and learn, log, evaluate and select, checkpoint."""
    start = time.perf_counter()
    run = _Run(config, run_dir)
    resumed = (run_dir / "checkpoint.pt").exists()
    if resumed:
        run.restore()
    elif source is not None:
        run.restore(source)
    # the calls before this one, up to their last checkpoint (None: a run from before timing)
    seconds_before = read_train_seconds(run_dir) if resumed else 0.0
    rounds_this_call = 0
    board = _tensorboard(run_dir / "tb", purge_step=run.episodes_done)
    while run.round < config.rounds:
        for step_round, budget in config.prune_schedule:
            if run.round == step_round:  # checkpoints come after rounds: exact on resume
                run.prune(budget)
        run.continue_l0_penalty()
        row = run.collect()
        done = run.round == config.rounds
        if done and "distill" in AGENTS[config.agent]:
            row["active_terms"] = run.distill()
        run.metrics.append([row])
        if board is not None:
            for key in ("return", "c1", "alpha_c2", "active_terms", "saturation", *UPDATE_METRICS):
                if row[key] != "":
                    board.add_scalar(f"train/{key}", row[key], row["episode"])
        if (config.eval_every and run.episodes_done % config.eval_every < config.num_envs) or done:
            rows = run.evaluate()
            if board is not None:
                for (set_name, noise), group in _groups(rows).items():
                    tag = f"eval/{set_name}{'_noisy' if noise else ''}"
                    for key in ("return", "c1", "alpha_c2"):
                        value = float(np.mean([r[key] for r in group]))
                        board.add_scalar(f"{tag}/{key}", value, row["episode"])
        if (
            config.checkpoint_every
            and run.episodes_done % config.checkpoint_every < config.num_envs
        ) or done:
            run.write_policy()
            run.checkpoint()
            if seconds_before is not None:
                write_train_seconds(run_dir, seconds_before + time.perf_counter() - start)
        if on_round is not None:
            on_round({**row, "wall_time": time.perf_counter() - start})
        rounds_this_call += 1
        if stop_after_rounds is not None and rounds_this_call >= stop_after_rounds:
            break
    if board is not None:
        board.close()


def _groups(rows: list[dict[str, Any]]) -> dict[tuple[str, float], list[dict[str, Any]]]:
    out: dict[tuple[str, float], list[dict[str, Any]]] = {}
    for r in rows:
        out.setdefault((r["set"], r["noise"]), []).append(r)
    return out


def _tensorboard(path: Path, purge_step: int):
    """A TensorBoard writer if ``tensorboard`` is installed (``pip install sparsepolicy[tb]``).

    ``purge_step`` drops events a crashed run wrote after its last checkpoint.
    """
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        return None
    return SummaryWriter(str(path), purge_step=purge_step or None)
