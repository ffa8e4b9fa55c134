"""Training runs: the loop of rounds, evaluation and model selection, checkpoints, resume.

A run is a sequence of *rounds*: ``num_envs`` episodes collected in lockstep and the learning
they feed, as the algorithm's collection says (:mod:`~sparsepolicy.experiments.collect`:
replay for TD3, DDPG and SAC, rollouts for PPO). How the learner treats the time limit is the
config's ``time_limit`` (the env always reports a truncation). Every ``eval_every`` episodes the
policy is evaluated on the validation and test sets; the actor with the best validation return
is kept as ``actor_selected.safetensors`` beside the final one. With ``prune.terms`` a
polynomial actor is pruned to that term budget before the round at ``prune.at_episode`` and
fine-tuned for the rest of the run (``prune_run`` does the same to a finished run, into a new
directory); a distilled agent's teacher becomes a sparse law after its last round
(:mod:`~sparsepolicy.experiments.stages`). Checkpoints are taken between rounds and hold
everything the next round depends on (networks, optimisers, replay buffer, every RNG state), so
a resumed run continues exactly as an uninterrupted one would: its files are bit-identical
(tested).

Nothing is written before the run is known to be valid: the PDE's definition
(:func:`~sparsepolicy.envs.require_valid_definition`), the config and the agent it builds are
checked first, so a refused run leaves no trace in its directory.
"""

from __future__ import annotations

import shutil
import time
import warnings
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from sparsepolicy._atomic import atomic_write_text
from sparsepolicy.agents import ALGORITHMS
from sparsepolicy.envs import IdentifiedPDE, check_device, make_vec, require_valid_definition
from sparsepolicy.experiments import provenance
from sparsepolicy.experiments.build import build_agent, on_cpu, require_buildable, warm_start
from sparsepolicy.experiments.collect import COLLECTIONS
from sparsepolicy.experiments.config import (
    AGENTS,
    MAX_EPISODES,
    MAX_PRUNE_TERMS,
    PruneConfig,
    TrainConfig,
    read_run_config,
)
from sparsepolicy.experiments.evaluate import (
    POLICY_FILES,
    evaluate_policy,
    evaluation_plan,
    selected_episode,
)
from sparsepolicy.experiments.identify import (
    REFIT_SEED,
    identify,
    identify_from,
    load_recording,
    record_episodes,
    register_model,
    save_identification,
    save_recording,
)
from sparsepolicy.experiments.laws import law_equations
from sparsepolicy.experiments.rollout import Step
from sparsepolicy.experiments.runlog import EVAL_COLUMNS, METRICS, UPDATE_METRICS, RunLog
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
from sparsepolicy.experiments.stages import distill_stage, prune_stage
from sparsepolicy.models import FieldFit, SensorModelTask
from sparsepolicy.policies import save_actor
from sparsepolicy.policies.distill import require_method

__all__ = ["default_fine_tuning_episodes", "prune_run", "pruned_config", "train"]

#: What a checkpoint holds.
CHECKPOINT_KEYS = ("round", "agent", "buffer", "numpy_rng", "torch_rng", "config")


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


def _warn_if_unexplained(identification) -> None:
    """Say so where a field model does not explain its data (a term outside its library):
    a law learned inside it, or from its episodes, may not control the true PDE."""
    fit = identification.fit
    if not isinstance(fit, FieldFit) or fit.explained:  # a sensor model has no library
        return
    warnings.warn(
        f"the field model of {identification.env} does not explain its data (residual "
        f"{fit.residual:.3g} above {fit.unexplained_level:g}: a term outside the library); a "
        "law learned from it may not control the true PDE (`sparsepolicy identify --env "
        f"{identification.env}` prints the model)",
        stacklevel=3,
    )


class _Run:
    """State of one training run (what a checkpoint holds), built without touching a file.

    Building it checks what a run needs before any work: the PDE's definition, the
    distillation method's package, and the agent the config describes (its layout on the PDE).
    """

    def __init__(self, config: TrainConfig):
        self.config = config
        require_valid_definition(config.pde_entry.pde)
        require_buildable(config, config.pde_entry.pde)
        method = AGENTS[config.agent].distill
        if method is not None:
            try:  # before the teacher is trained, not after
                require_method(method)
            except ImportError as err:
                raise ValueError(f"agent {config.agent!r}: {err}") from err
        # a model-based agent learns inside a model of the PDE or task, identified here (the
        # same config identifies the same model, so a resumed run finds it again)
        self.identification = None
        self.env_id = config.pde_entry.env_id
        spec = AGENTS[config.agent]
        if spec.model or spec.dyna:
            self.identification = identify(
                config.env, config.model_real_steps, seed=config.seed, **self.fit_options
            )
            _warn_if_unexplained(self.identification)
            model_id = self._register(self.identification.model)
            if spec.model:  # it learns inside the model; a Dyna agent on the true env
                self.env_id = model_id
        self.env = self._make_env(self.env_id)
        self.pde = self.env.pde
        self.warm_start = warm_start(config, self.pde)
        self.agent = build_agent(config, self.pde, self.warm_start).to(check_device(config.device))
        agent_cls, _ = ALGORITHMS[config.algorithm]
        self.collection = COLLECTIONS[agent_cls.collection](config, self.env, self.agent)
        if spec.dyna:  # its replay also takes the model's episodes
            self.collection.imagine_in(self._make_env(model_id))
        self.rng = np.random.default_rng(config.seed)
        self.round = 0
        self.eval_plan = evaluation_plan(self.pde.parameters, config)
        self.distilled: torch.nn.Module | None = None
        # control steps so far (shared/SPEC.md section 10): inside an identified model its
        # own steps are model steps, and the real ones are what the model cost (a Dyna
        # agent's too, before its own real ones)
        self.in_model = isinstance(self.pde, IdentifiedPDE | SensorModelTask)
        if self.in_model:
            cost = self.pde.real_steps
        else:
            cost = 0 if self.identification is None else self.identification.real_steps
        self.steps = {"real": cost, "model": 0}
        self.counted = "model" if self.in_model else "real"  # where this run's own steps go

    @property
    def episodes_done(self) -> int:
        return self.round * self.config.num_envs

    @property
    def fit_options(self) -> dict[str, Any]:
        """The model fit's options: a field model's sub-steps on a PDE, a sensor model's
        degree and delays on a task."""
        config = self.config
        if not config.pde_entry.is_task:
            return {"substeps": config.model_substeps}
        return {"degree": config.model_degree, "delays": config.model_delays}

    def _register(self, model) -> str:
        return register_model(model, self.config.env, model.name).env_id

    def _make_env(self, env_id: str):
        """The run's vector env of ``env_id``: the PDE's, a model's."""
        config = self.config
        return make_vec(
            env_id,
            config.num_envs,
            autoreset_mode="Disabled",
            max_episode_steps=config.max_episode_steps,
            device=config.env_device,
        )

    def refit(self, run_dir: Path, k: int) -> None:
        """Refit ``k`` (SINDy-RL's loop): run the current law on the true env for
        ``model_refit_steps`` real control steps (:func:`record_episodes`, half of the
        episodes with exploration noise), refit the model on every recording so far, write
        both under ``models/refit-<k>/`` (and the model to ``model.json``), and train inside
        the new model from here on."""
        config = self.config
        seed = REFIT_SEED + 100 * k + config.seed
        recording = record_episodes(
            config.env, config.model_refit_steps, seed=seed, law=self.policy
        )
        out = run_dir / "models" / f"refit-{k}"
        out.mkdir(parents=True, exist_ok=True)
        save_recording(recording, out / "data.npz")
        self._use_refit(recording)
        save_identification(self.identification, out)
        save_identification(self.identification, run_dir)
        self.steps["real"] += recording.real_steps

    def _use_refit(self, recording) -> None:
        """Refit the model with ``recording`` added and train inside it: a new vector env,
        and a collection fed by it with the old one's state."""
        before = self.identification
        self.identification = identify_from(
            self.config.env, [*before.data, recording], before.holdout, **self.fit_options
        )
        self.env.close()
        self.env_id = self._register(self.identification.model)
        self.env = self._make_env(self.env_id)
        self.pde = self.env.pde
        state = self.collection.state_dict()
        agent_cls, _ = ALGORITHMS[self.config.algorithm]
        self.collection = COLLECTIONS[agent_cls.collection](self.config, self.env, self.agent)
        self.collection.load_state_dict(state)

    def checkpoint(self, path: Path) -> None:
        state = self.collection.state_dict()
        save_checkpoint(
            path,
            {  # the keys of CHECKPOINT_KEYS
                "round": self.round,
                "agent": self.agent.state_dict(),
                "buffer": {k: torch.from_numpy(v) for k, v in state.items()},
                "numpy_rng": self.rng.bit_generator.state,
                "torch_rng": torch.get_rng_state(),
                **_device_rng_state(self.agent.device),
                "config": self.config.to_dict(),
                "steps": dict(self.steps),
            },
        )

    def restore(self, path: Path, source_config: TrainConfig | None = None) -> None:
        """Load the checkpoint at ``path``: this run's, or with ``source_config`` the final
        checkpoint of that finished run, which this run continues (``prune_run``)."""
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
        self.steps = dict(state["steps"]) if "steps" in state else self._steps_from_logs(path)
        self.agent.load_state_dict(state["agent"])
        # the refits done before the checkpoint, from their saved data (a later one reruns)
        for k, at in enumerate(self.config.refit_rounds, 1):
            if at < self.round:
                self._use_refit(load_recording(path.parent / "models" / f"refit-{k}" / "data.npz"))
        self.collection.load_state_dict({k: v.numpy() for k, v in state["buffer"].items()})
        self.rng.bit_generator.state = state["numpy_rng"]
        torch.set_rng_state(state["torch_rng"])
        _set_device_rng_state(self.agent.device, state)

    def _steps_from_logs(self, checkpoint: Path) -> dict[str, int]:
        """The step counts of a checkpoint written before they were kept, read back from the
        logs beside it: every round's steps, and the validation episodes at full length (a
        validation episode that blew up is counted whole)."""
        done = self.episodes_done

        def rows(name: str, columns) -> list[dict[str, str]]:
            log = CsvLog(checkpoint.parent / name, columns)
            return [r for r in log.read() if int(r["episode"]) <= done]

        validation = sum(r["set"] == "validation" for r in rows("eval.csv", EVAL_COLUMNS))
        steps = sum(int(r["env_steps"]) for r in rows("metrics.csv", METRICS))
        steps += validation * (self.config.max_episode_steps or self.env.max_episode_steps)
        counts = dict(self.steps)  # as built: what a model cost, nothing of the run's own
        counts[self.counted] += steps
        return counts

    def collect(self) -> dict[str, Any]:
        """One round of episodes and its learning; the round's ``metrics.csv`` row."""
        result = self.collection.run_round(self.rng, self.round)
        self.round += 1
        episodes, updates = result.episodes, result.updates
        self.steps[self.counted] += int(episodes.steps.sum())
        self.steps["model"] += result.model_steps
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
            "saturation": result.saturation,
            "updates": self.agent.updates,
            "env_steps": int(episodes.steps.sum()),
            "real_steps": self.steps["real"],
            "model_steps": self.steps["model"],
        }

    def evaluate(self, log: RunLog, run_dir: Path) -> None:
        """The evaluation protocol (the contract's) on the current policy, then model
        selection: the actor is kept as ``actor_selected`` when its clean validation return is
        the best so far (validation only, never the test sets)."""
        n_validation = len(self.eval_plan[0][1])  # the plan's first entry: validation

        def count(step: Step) -> None:  # selection's steps count, the test sets' do not
            self.steps[self.counted] += int(step.alive[:n_validation].sum())

        steps = self.config.max_episode_steps
        if self.in_model:  # selection on the model's episodes, the test sets on the true PDE
            rows = evaluate_policy(self.env_id, self.policy, self.eval_plan[:1], steps, count)
            rows += evaluate_policy(
                self.config.pde_entry.env_id, self.policy, self.eval_plan[1:], steps
            )
        else:
            rows = evaluate_policy(self.env_id, self.policy, self.eval_plan, steps, count)
        log.evaluation(self.episodes_done, [{"episode": self.episodes_done, **r} for r in rows])
        if selected_episode(log.evals.read(), self.config) == self.episodes_done:
            self.write_policy(run_dir, "selected")

    def policy(self, obs: np.ndarray) -> np.ndarray:
        """The run's deterministic policy: the agent's, or once distilled, the fitted law's."""
        if self.distilled is None:
            return self.agent.act(obs)
        with torch.no_grad():
            return self.distilled(torch.as_tensor(obs, dtype=torch.float32)).numpy()

    def continue_l0_penalty(self) -> None:
        """Set the actor's L0 penalty for this round (``TrainConfig.l0_penalty_at``): a
        function of the episodes done, so a resumed run continues the schedule exactly."""
        if self.config.l0_penalty_growth != 1.0 and not self.agent.actor.is_pruned:
            penalty = self.config.l0_penalty_at(self.episodes_done)
            self.agent.actor.dictionary.l0_penalty = penalty

    def continue_gate_settling(self) -> None:
        """Set how far the actor's L0 gates have settled this round
        (``TrainConfig.gate_settling_at``), a function of the episodes done (exact on
        resume)."""
        gate = getattr(getattr(self.agent.actor, "dictionary", None), "gate", None)
        if self.config.gate_settling and gate is not None and not self.agent.actor.is_pruned:
            gate.settle(self.config.gate_settling_at(self.episodes_done))

    def write_policy(self, run_dir: Path, which: str = "final") -> None:
        """Save the run's current policy as its ``final`` or ``selected`` actor (and, for a
        polynomial law, ``equations.txt`` / ``equations_selected.txt``)."""
        actor = on_cpu(self.agent.actor if self.distilled is None else self.distilled)
        save_actor(actor, run_dir / POLICY_FILES[which])
        if hasattr(actor, "equations"):
            name = "equations.txt" if which == "final" else f"equations_{which}.txt"
            law = law_equations(actor, self.pde)
            atomic_write_text(run_dir / name, str(law) + "\n")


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
    start = time.perf_counter()
    run_dir = Path(run_dir)
    origin = None if source is None else _source_run(config, Path(source))
    run = _Run(config)  # checks everything the run needs; nothing is written before
    created = not run_dir.exists()
    with run_lock(run_dir):
        try:
            resuming = _prepare(config, run_dir, resume, overwrite)
            if origin is not None and not resuming:
                for name in ("metrics.csv", "eval.csv"):
                    shutil.copyfile(origin[0] / name, run_dir / name)
            hyper = config.algorithm_config
            precisions = (
                getattr(hyper, "critic_precision", ""),
                getattr(hyper, "actor_precision", ""),
            )
            auto = "auto" in precisions
            provenance.record(run_dir, resuming, strict_provenance, auto_precision=auto)
            if run.warm_start is not None and not resuming:
                write_json(run_dir / "init.json", run.warm_start.describe())
            if run.identification is not None:
                save_identification(run.identification, run_dir)
            if resuming:
                run.restore(run_dir / "checkpoint.pt")
            elif origin is not None:  # refused here if the source run is not finished
                run.restore(origin[0] / "checkpoint.pt", origin[1])
        except BaseException:
            if created:  # refused before its first round: the directory it made goes again
                shutil.rmtree(run_dir, ignore_errors=True)
            raise
        # the calls before this one, up to their last checkpoint (None: a run from before timing)
        seconds_before = read_train_seconds(run_dir) if resuming else 0.0
        _train_rounds(run, run_dir, on_round, stop_after_rounds, start, seconds_before)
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
    in whole rounds (docs/few-term-laws.md)."""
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
    if not AGENTS[stored.agent].has_law:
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
    # the bounds of the fields they become, named as the config names them, 0 excluded
    for name, value, largest in (
        ("prune.terms", terms, MAX_PRUNE_TERMS),
        ("fine-tuning episodes", episodes, MAX_EPISODES - stored.episodes),
    ):
        if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= largest:
            raise ValueError(f"{name} must be an integer in [1, {largest}]; got {value!r}")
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
                f"{run_dir} already holds a run: continue it with --resume, replace it with "
                "--overwrite, or pick a new --out"
            )
    resuming = resume and checkpoint.exists()
    if not resuming:
        clear_run(run_dir)
    write_json(config_path, config.to_dict())
    return resuming


def _train_rounds(
    run: _Run,
    run_dir: Path,
    on_round: Callable[[dict[str, Any]], None] | None,
    stop_after_rounds: int | None,
    start: float,
    seconds_before: float | None,
) -> None:
    """The training loop: (prune,) collect and learn, log, evaluate and select, checkpoint.

    ``timing.json`` gets ``seconds_before`` (the earlier calls' training time, ``None`` for a
    run begun before it was recorded) plus this call's since ``start`` at every checkpoint."""
    config = run.config
    rounds_this_call = 0
    with RunLog(run_dir, run.episodes_done) as log:
        while run.round < config.rounds:
            for k, at in enumerate(config.refit_rounds, 1):
                if run.round == at:  # before the round, after the checkpoint: exact on resume
                    run.refit(run_dir, k)
            for step_round, budget in config.prune_schedule:
                if run.round == step_round:  # checkpoints come after rounds: exact on resume
                    prune_stage(run.agent, config, run.pde, run_dir, budget, run.episodes_done)
            run.continue_l0_penalty()
            run.continue_gate_settling()
            row = run.collect()
            done = run.round == config.rounds
            if done and AGENTS[config.agent].distill:
                run.distilled = distill_stage(run.agent, config, run.pde, run_dir)
                row["active_terms"] = int(run.distilled.active_terms().count)
            log.round(row)
            if _due(config.eval_every, run.episodes_done, config.num_envs) or done:
                run.evaluate(log, run_dir)
            if _due(config.checkpoint_every, run.episodes_done, config.num_envs) or done:
                run.write_policy(run_dir)
                run.checkpoint(run_dir / "checkpoint.pt")
                if seconds_before is not None:
                    write_train_seconds(run_dir, seconds_before + time.perf_counter() - start)
            if on_round is not None:
                on_round({**row, "wall_time": time.perf_counter() - start})
            rounds_this_call += 1
            if stop_after_rounds is not None and rounds_this_call >= stop_after_rounds:
                break


def _due(every: int, episodes_done: int, num_envs: int) -> bool:
    """Whether the round that ended at ``episodes_done`` crossed a multiple of ``every``
    episodes (``every = 0``: never)."""
    return bool(every) and episodes_done % every < num_envs
