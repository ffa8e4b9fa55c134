"""The one place that builds a run's actor and agent from its config and PDE.

``config.agent`` names an :data:`~sparsepolicy.experiments.config.AGENTS` spec: which algorithm
learns (``ALGORITHMS``), which actor it trains (a network, one sparse polynomial law per
actuator, or one law shared by every actuator), whether the actor observes the parameters, and
its sparsity. Training, the benchmarks and the tests build agents here and nowhere else.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from sparsepolicy._hardware import resolve_precision
from sparsepolicy.agents import ALGORITHMS, Agent
from sparsepolicy.envs import ExternalTask, local_actor_layout, observation_names
from sparsepolicy.experiments.config import AGENTS, TrainConfig
from sparsepolicy.policies import (
    LocalPolynomialActor,
    PolynomialLibrary,
    local_inputs_matrix,
    make_actor,
    observation_library,
    observation_library_size,
)

__all__ = [
    "MAX_DICTIONARY_COEFFICIENTS",
    "WarmStart",
    "build_actor",
    "build_agent",
    "dictionary_library",
    "local_critic_inputs",
    "on_cpu",
    "require_buildable",
    "warm_start",
]

#: The most coefficients a law per actuator may have (its library's terms times the actuators).
#: At 32 actuators (``ks-88``, 228,480) such a law already learns nothing where the shared law
#: learns (docs/shared-laws.md); a 2-D lattice of 8 x 8 would need 3.2 million.
MAX_DICTIONARY_COEFFICIENTS = 1_000_000


def dictionary_library(
    pde, obs_dim: int, degree: int, parameter_degree: int | None = None
) -> PolynomialLibrary:
    """The per-actuator polynomial library on the first ``obs_dim`` observation columns (the
    sensors, then the observed parameters), with the parameters' degree capped at
    ``parameter_degree``: what ``*-poly-*`` actors and distilled laws are made of."""
    names = observation_names(pde)[:obs_dim]
    return observation_library(names, degree, obs_dim - pde.n_sensors, parameter_degree)


def _observed_columns(config: TrainConfig, pde) -> list[int]:
    """The observation columns the actor reads: everything, or the sensors only for an agent
    that does not observe the parameters (``td3-no-param``)."""
    n_sensors = pde.n_sensors
    return list(
        range(n_sensors + pde.parameters.dim if AGENTS[config.agent].observe_mu else n_sensors)
    )


def require_buildable(config: TrainConfig, pde) -> None:
    """Refuse, before anything is built, gradients through an external task that is not a
    torch function (a model-based agent identifies a sensor model of it first), and an agent
    whose actor would be a law per actuator with more than
    :data:`MAX_DICTIONARY_COEFFICIENTS` coefficients.

    Raises:
        ValueError: Naming the task; or the terms, the actuators and the shared law's size.
    """
    gradient = ALGORITHMS[config.algorithm][0].collection == "gradient"
    if gradient and isinstance(pde, ExternalTask) and not pde.differentiable:
        if not AGENTS[config.agent].model:
            raise ValueError(f"agent {config.agent!r}: " + str(pde.refuse("analytic gradients")))
    if AGENTS[config.agent].actor != "sparse_polynomial":
        return
    obs_dim = len(_observed_columns(config, pde))
    terms = observation_library_size(
        obs_dim, config.degree, obs_dim - pde.n_sensors, config.parameter_degree
    )
    coefficients = terms * pde.n_actuators
    if coefficients <= MAX_DICTIONARY_COEFFICIENTS:
        return
    window = local_actor_layout(pde, config.window)
    shared = observation_library_size(
        len(window["window_names"]) + len(window["parameter_names"]),
        config.degree,
        len(window["parameter_names"]),
        config.parameter_degree,
    )
    raise ValueError(
        f"agent {config.agent!r} on {config.env!r}: a degree-{config.degree} law per actuator "
        f"has {terms:,} terms x {pde.n_actuators} actuators = {coefficients:,} coefficients, "
        f"more than the {MAX_DICTIONARY_COEFFICIENTS:,} such a law can learn with; use "
        f"'l0-local-td3', one law shared by the actuators ({shared} terms)"
    )


def build_actor(config: TrainConfig, pde) -> torch.nn.Module:
    """The actor of ``config.agent`` for ``pde``, initialised from the global torch generator
    (:func:`build_agent` seeds it).

    Raises:
        ValueError: The config asks for a layout the PDE does not have (e.g. a local window
            larger than its sensors), or a law per actuator too large to learn
            (:func:`require_buildable`), named.
    """
    require_buildable(config, pde)
    spec = AGENTS[config.agent]
    obs_dim, act_dim = len(_observed_columns(config, pde)), pde.n_actuators
    hyper = config.algorithm_config
    if spec.actor == "mlp":
        return make_actor(
            "mlp",
            obs_dim=obs_dim,
            act_dim=act_dim,
            hidden_sizes=hyper.actor_hidden,
            normalize_inputs=getattr(hyper, "normalize", False),
            init_bound=spec.init_bound,
            # TD3 and DDPG set it ("auto": bf16 with AMX); SAC and PPO keep fp32
            precision=resolve_precision(getattr(hyper, "actor_precision", "float32")),
        )
    # a sparse dictionary: one law per actuator, or one shared by all (local)
    degrees = {"degree": config.degree, "parameter_degree": config.parameter_degree}
    if spec.shared_law:
        laws = {**local_actor_layout(pde, config.window), **degrees}
    else:
        laws = {"library": dictionary_library(pde, obs_dim, **degrees)}
    return make_actor(
        spec.actor,
        obs_dim=obs_dim,
        act_dim=act_dim,
        **laws,
        sparsity=spec.sparsity,
        l0_penalty=config.l0_penalty,
        l1_penalty=config.l1_penalty,
    )


def build_agent(config: TrainConfig, pde, start: WarmStart | None = None) -> Agent:
    """The agent of ``config.agent`` for ``pde`` (TD3, DDPG, SAC or PPO around its actor),
    seeded by ``config.seed``; with ``config.init_from`` started from that run: ``start``
    (:func:`warm_start`, read here if not given)."""
    columns = _observed_columns(config, pde)
    torch.manual_seed(config.seed)
    actor = build_actor(config, pde)
    source = start if start is not None else warm_start(config, pde)
    if source is not None:
        actor.load_state_dict(source.law.state_dict())  # before the agent copies it (targets)
    agent_cls, _ = ALGORITHMS[config.algorithm]
    local = getattr(config.algorithm_config, "critic", "global") == "local"
    agent = agent_cls(
        actor,
        len(columns),
        pde.n_actuators,
        config.algorithm_config,
        seed=config.seed,
        observation_indices=None if AGENTS[config.agent].observe_mu else columns,
        time_feature=config.learner_time_limit == "time-to-go",
        **({"critic_inputs": local_critic_inputs(config, pde)} if local else {}),
    )
    if source is not None:
        source.copy_critics(agent)
    return agent


def local_critic_inputs(config: TrainConfig, pde) -> np.ndarray:
    """Each actuator's local critic inputs (``critic = "local"``): its ``critic_window``
    nearest sensors, then its local parameters where the agent observes the parameters, as
    the ``(observed columns, Na * n_local)`` map of ``policies.local_inputs_matrix``.

    Raises:
        ValueError: A window the PDE's layout does not have, named.
    """
    window = config.algorithm_config.critic_window
    section = config.algorithm_config.section
    try:
        layout = local_actor_layout(pde, window)
    except ValueError as err:
        raise ValueError(f"{section}.critic_window: {err}") from err
    windows = np.asarray(layout["sensor_windows"], dtype=np.int64)
    weights = np.asarray(layout["parameter_weights"], dtype=np.float64)
    columns = np.asarray(layout["parameter_columns"], dtype=np.int64)
    if not AGENTS[config.agent].observe_mu:  # the blind agent's critic is blind too
        weights, columns = weights[:, :0, :0], columns[:0]
    return local_inputs_matrix(len(_observed_columns(config, pde)), windows, columns, weights)


@dataclass(frozen=True)
class WarmStart:
    """What a run started from another (``config.init_from``) takes of it.

    Attributes:
        run: The source run directory.
        trained_on: The PDE the source run trained on.
        law: The source's selected law rebuilt on this run's layout.
        critics: The source agent's modules other than its actor (its final checkpoint's),
            ``{name: state_dict}``, where this run's algorithm and their shapes match, else
            empty.
        critics_note: How the critics start, said plainly (``init.json``).
    """

    run: Path
    trained_on: str
    law: torch.nn.Module
    critics: dict[str, dict]
    critics_note: str

    def copy_critics(self, agent: Agent) -> None:
        for name, state in self.critics.items():
            getattr(agent, name).load_state_dict(state)

    def describe(self) -> dict[str, str]:
        """The ``init.json`` record."""
        return {
            "init_from": str(self.run),
            "trained_on": self.trained_on,
            "law": "actor_selected.safetensors, rebuilt on this PDE's layout",
            "critics": self.critics_note,
        }


def warm_start(config: TrainConfig, pde) -> WarmStart | None:
    """What ``config.init_from`` gives a run on ``pde`` (``None`` without it).

    Raises:
        ValueError: The source is no finished shared-law run, or its law does not fit this
            run's actor (another window, other local parameters, another degree or sparsity),
            named; before anything is trained.
    """
    return None if config.init_from is None else _read_warm_start(config, pde)


def _read_warm_start(config: TrainConfig, pde) -> WarmStart:
    # late import: evaluate reads runs, build makes them (no cycle at import time)
    from sparsepolicy.experiments.evaluate import load_run_policy

    source = Path(config.init_from)
    where = f"init_from {str(source)!r}"
    try:
        _, law, source_config = load_run_policy(source, "selected")
    except (ValueError, FileNotFoundError) as err:
        raise ValueError(f"{where}: {err}") from err
    if not isinstance(law, LocalPolynomialActor):
        raise ValueError(
            f"{where}: its {source_config.agent} law is one per actuator of "
            f"{source_config.env}; only a shared law (l0-local-*, l1-local-*) starts a run"
        )
    target = build_actor(config, pde)
    # an L0 law moves into a dictionary without gates (an ARS run's) by its test-time
    # coefficients, the same function; the other way its gates would have to be made up
    gateless = target.dictionary.gate is None
    compared = ("degree", "parameter_degree") + (() if gateless else ("sparsity",))
    differences = [
        f"{key} {law.config()[key]!r} here, {target.config()[key]!r} there"
        for key in compared
        if law.config()[key] != target.config()[key]
    ]
    try:
        if differences:
            raise ValueError("the dictionaries differ: " + "; ".join(differences))
        rebuilt = law.on_layout(local_actor_layout(pde, config.window))
        if gateless:
            with torch.no_grad():
                target.dictionary.xi.copy_(rebuilt.dictionary.coefficients())
            if rebuilt.is_pruned:
                target.fix_mask(rebuilt.dictionary.mask)
        else:
            target.load_state_dict(rebuilt.state_dict())
    except ValueError as err:
        raise ValueError(
            f"{where}: its {source_config.agent} law from {source_config.env} does not fit "
            f"{config.agent} on {config.env}: {err}"
        ) from err
    return WarmStart(
        source, source_config.env, target, *_source_critics(config, pde, source_config, source)
    )


def _source_critics(
    config: TrainConfig, pde, source_config: TrainConfig, source: Path
) -> tuple[dict[str, dict], str]:
    """The source run's critics where they fit this run's (``WarmStart.critics``), and how
    the critics start."""
    from sparsepolicy.experiments.runs import load_checkpoint

    if source_config.algorithm != config.algorithm:
        return {}, f"fresh: the source learned with {source_config.algorithm}"
    checkpoint = source / "checkpoint.pt"
    if not checkpoint.is_file():
        return {}, "fresh: the source run kept no checkpoint"
    mine = build_agent(replace(config, init_from=None), pde)
    theirs = build_agent(replace(source_config, init_from=None), source_config.pde_entry.pde)
    kinds = [getattr(a.config, "critic", "global") for a in (theirs, mine)]
    if kinds[0] != kinds[1]:
        return {}, f"fresh: the source's critic is {kinds[0]}, this run's {kinds[1]}"
    sizes = [(a.critic_obs_dim, a.act_dim) for a in (theirs, mine)]
    if kinds[1] == "global" and sizes[0] != sizes[1]:
        (obs_there, act_there), (obs_here, act_here) = sizes
        return {}, (
            f"fresh: they read the observation and the action, {obs_there} + {act_there} "
            f"inputs in the source ({source_config.env}) and {obs_here} + {act_here} here"
        )
    modules = ALGORITHMS[config.algorithm][0].checkpointed_modules
    names = [n for n in modules if "actor" not in n and n != "policy"]
    state = load_checkpoint(checkpoint)["agent"]

    def shapes(module_states):
        return {n: {k: tuple(v.shape) for k, v in module_states[n].items()} for n in names}

    if shapes(state) != shapes({n: getattr(mine, n).state_dict() for n in names}):
        return {}, "fresh: the source's critics have other widths or windows"
    return {n: state[n] for n in names}, (
        f"copied from the source run's final checkpoint ({', '.join(names)})"
    )


def on_cpu(module: torch.nn.Module) -> torch.nn.Module:
    """``module`` itself on the CPU, else a CPU copy of it: the laws' analysis (equations,
    pruning) runs on the CPU whatever device the agent learns on."""
    on_device = any(p.device.type != "cpu" for p in module.parameters())
    return copy.deepcopy(module).cpu() if on_device else module
