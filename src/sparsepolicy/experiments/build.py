"""The one place that builds a run's actor and agent from its config and PDE.

``config.agent`` names an :data:`~sparsepolicy.experiments.config.AGENTS` spec: which algorithm
learns (``ALGORITHMS``), which actor it trains (a network, one sparse polynomial law per
actuator, or one law shared by every actuator), whether the actor observes the parameters, and
its sparsity. Training, the benchmarks and the tests build agents here and nowhere else.
"""

from __future__ import annotations

import copy

import torch

from sparsepolicy._hardware import resolve_precision
from sparsepolicy.agents import ALGORITHMS, Agent
from sparsepolicy.envs import local_actor_layout, observation_names
from sparsepolicy.experiments.config import AGENTS, TrainConfig
from sparsepolicy.policies import (
    PolynomialLibrary,
    make_actor,
    observation_library,
    observation_library_size,
)

__all__ = [
    "MAX_DICTIONARY_COEFFICIENTS",
    "build_actor",
    "build_agent",
    "dictionary_library",
    "on_cpu",
    "require_buildable",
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
    """Refuse, before anything is built, an agent whose actor would be a law per actuator
    with more than :data:`MAX_DICTIONARY_COEFFICIENTS` coefficients.

    Raises:
        ValueError: Naming the terms, the actuators and the shared law's size instead.
    """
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
    if spec.actor == "local_polynomial":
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


def build_agent(config: TrainConfig, pde) -> Agent:
    """The agent of ``config.agent`` for ``pde`` (TD3, DDPG, SAC or PPO around its actor),
    seeded by ``config.seed``."""
    columns = _observed_columns(config, pde)
    torch.manual_seed(config.seed)
    actor = build_actor(config, pde)
    agent_cls, _ = ALGORITHMS[config.algorithm]
    return agent_cls(
        actor,
        len(columns),
        pde.n_actuators,
        config.algorithm_config,
        seed=config.seed,
        observation_indices=None if AGENTS[config.agent].observe_mu else columns,
        time_feature=config.learner_time_limit == "time-to-go",
    )


def on_cpu(module: torch.nn.Module) -> torch.nn.Module:
    """``module`` itself on the CPU, else a CPU copy of it: the laws' analysis (equations,
    pruning) runs on the CPU whatever device the agent learns on."""
    on_device = any(p.device.type != "cpu" for p in module.parameters())
    return copy.deepcopy(module).cpu() if on_device else module
