"""Typed, validated training configuration with presets, loadable from YAML / TOML / JSON."""

from __future__ import annotations

import json
import tomllib
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from types import MappingProxyType
from typing import Any, ClassVar

import torch
import yaml

from sparsepolicy._fields import Rule, check_fields, option
from sparsepolicy.agents import (
    ALGORITHMS,
    APGConfig,
    ARSConfig,
    DDPGConfig,
    PPOConfig,
    SACConfig,
    TD3Config,
)
from sparsepolicy.envs import PDEEntry, pde_entry
from sparsepolicy.experiments.presets import pde_auto, pde_presets
from sparsepolicy.policies.pruning import BUDGET_SCOPES, SELECTIONS

__all__ = [
    "AGENTS",
    "DICTIONARY_ACTORS",
    "FIELD_GROUPS",
    "FIRST_FORMAT_FIELDS",
    "REPRODUCE_AGENTS",
    "SECTIONS",
    "SEEDS",
    "TIME_LIMITS",
    "AgentSpec",
    "PruneConfig",
    "TrainConfig",
    "agent_spec",
    "load_config",
    "preset",
    "preset_agent",
    "read_run_config",
    "run_label",
    "seed_sequence",
]

#: Bounds against mistyped or forged configs (checked before anything is built). A polynomial
#: dictionary of degree d in n inputs has C(n + d, d) features: degree 6 in 11 inputs is 12,376.
MAX_DEGREE = 6
MAX_NUM_ENVS = 65_536
MAX_EPISODES = 10_000_000
#: Largest term budget of a prune (``prune.terms``; 0 is no pruning).
MAX_PRUNE_TERMS = 10_000_000
MAX_BUFFER = 100_000_000

#: How the learner may treat the episode's time limit (the env always reports a truncation):
#:
#: - ``"bootstrap"``: bootstrap through it, i.e. learn the infinite-horizon discounted value;
#: - ``"terminal"``: no bootstrap at the time limit (the finite-horizon objective of the paper's
#:   eq. 4), with a critic that does not see how much time is left;
#: - ``"time-to-go"``: no bootstrap at the time limit, and the critics (or PPO's value) see the
#:   fraction of the episode left, ``(T - t) / T``, as one more input (Pardo et al. 2018, "Time
#:   limits in reinforcement learning"), so the finite-horizon value is a function of their input.
TIME_LIMITS = ("bootstrap", "terminal", "time-to-go")

#: The actors with a sparse dictionary (a law to print, prune and export), by agent name part.
DICTIONARY_ACTORS = {"poly": "sparse_polynomial", "local": "local_polynomial"}


@dataclass(frozen=True)
class AgentSpec:
    """One agent of :data:`AGENTS`: an algorithm, its actor and what the actor sees.

    Attributes:
        name: The agent's key in ``AGENTS`` (``TrainConfig.agent``).
        algorithm: A key of ``ALGORITHMS``, so of ``SECTIONS`` (its hyperparameters).
        actor: ``"mlp"``, or a dictionary actor (a value of :data:`DICTIONARY_ACTORS`).
        sparsity: ``"l0"`` or ``"l1"`` for a dictionary actor, ``None`` for the MLP.
        observe_mu: Whether actor and critics see the PDE's parameters (else the sensors only).
        distill: A method of ``DISTILL_METHODS``: the trained MLP is distilled into a sparse law,
            which is then the run's policy; ``None``: no distillation.
        init_bound: The MLP's output layer starts ``U(-init_bound, init_bound)`` (``None``: the
            layer's default initialisation).
        overrides: Hyperparameters of the algorithm's section, always applied over it.
        defaults: Config fields that :func:`preset` applies (so the CLI, sweeps and
            ``reproduce``), under any value the user sets.
        model: The agent learns inside a model identified first from ``model_real_steps``
            real control steps (:mod:`sparsepolicy.experiments.identify`): a field model of a
            PDE, a sensor model of an external task. It selects on the model's validation
            episodes, and its test sets are scored on the true PDE or task.
        dyna: The agent identifies a model the same way but learns on the true env, adding
            ``dyna_ratio`` rounds of model episodes to its replay after each real round
            (Dyna, Sutton 1991; SINDy-RL's off-policy form).
    """

    name: str
    algorithm: str
    actor: str = "mlp"
    sparsity: str | None = None
    observe_mu: bool = True
    distill: str | None = None
    init_bound: float | None = None
    overrides: Mapping[str, Any] = field(default_factory=dict)
    defaults: Mapping[str, Any] = field(default_factory=dict)
    model: bool = False
    dyna: bool = False

    @property
    def has_law(self) -> bool:
        """Whether the actor is a sparse dictionary: a law to print, prune and export."""
        return self.actor in DICTIONARY_ACTORS.values()

    @property
    def shared_law(self) -> bool:
        """Whether the actor is one law shared by the actuators (read at each one's window)."""
        return self.actor == DICTIONARY_ACTORS["local"]


def _tuned_dnn(name: str, **fields: Any) -> AgentSpec:
    """TD3's DNN as a careful practitioner runs it: observation and reward normalisation,
    gradient-norm clipping at 10 and DDPG's near-zero output layer; ``fields`` add to it."""
    return AgentSpec(
        name,
        "td3",
        init_bound=3e-3,
        overrides={"normalize": True, "max_grad_norm": 10.0},
        **fields,
    )


#: An algorithm's agents besides its DNN and its four sparse-law agents.
_VARIANTS = {
    "td3": (
        AgentSpec("td3-no-param", "td3", observe_mu=False),
        _tuned_dnn("td3-tuned"),
        # one Q network shared by the actuators: on 64 jets one Q of the whole flow takes the
        # DNN to 0.7x the zero action's c1 on Kolmogorov flow, this one to 0.05x; 64-64 as in
        # the ks-44 study, and an update costs a tenth of 256-256's
        # (benchmarks/scale_updates.py; docs/environments.md, "The 8 x 8 study")
        _tuned_dnn(
            "td3-tuned-local", defaults={"td3": {"critic": "local", "critic_hidden": (64, 64)}}
        ),
        AgentSpec("td3-distilled", "td3", distill="stlsq"),
        AgentSpec("td3-distilled-l0", "td3", distill="l0"),
    ),
}
#: Measured config defaults by agent (docs/shared-laws.md): the one shared law learns 1.6x
#: faster with a 3x larger actor step and ends as good; the per-actuator laws keep the paper's.
#: Random search runs 2 x 8 directions x 9 parameters (KS's training grid) per round, for 40
#: rounds of 250-step episodes, evaluated every 10 rounds (measured on KS: docs/algorithms.md).
_SEARCH = {
    "num_envs": 144,
    "episodes": 144 * 40,
    "warmup_episodes": 0,
    "eval_every": 144 * 10,
    "checkpoint_every": 144 * 10,
    "ars": {"horizon": 250},
}
#: Analytic policy gradients run 18 episodes (2 per KS training parameter) of 250 steps per
#: round, for 4 rounds with one evaluation at the end, at a 4x larger L0 penalty than TD3's
#: (measured on KS and CDR: docs/algorithms.md, "Gradients through the solver").
_GRADIENT = {
    "num_envs": 18,
    "episodes": 18 * 4,
    "warmup_episodes": 0,
    "eval_every": 18 * 4,
    "checkpoint_every": 18 * 4,
    "apg": {"horizon": 250},
}
#: Learning inside a field model: the shared L0 law by gradients through the model, with
#: ``fast``'s settings (docs/models.md: from 2,000 real control steps it scores as ``fast``).
_VARIANTS["apg"] = (
    AgentSpec(
        "l0-local-model-apg",
        "apg",
        DICTIONARY_ACTORS["local"],
        "l0",
        model=True,
        defaults={**_GRADIENT, "l0_penalty": 2e-3, "gate_settling": 0.5},
    ),
)
#: Dyna: TD3's shared law on the true env, with model episodes mixed into its replay: 24
#: real episodes (8 of them random warm-up), each real round followed by 8 rounds in the
#: model: of 24 / 8 and 16 / 16 (seed 1's best on validation of five budgets), the better
#: median of the true KS's validation c1 over 4 seeds, 0.058 against 0.076
#: (`benchmarks/dyna.py --budgets 16/16,24/8`; docs/models.md, "Dyna").
_VARIANTS["td3"] = (
    *_VARIANTS["td3"],
    AgentSpec(
        "l0-local-dyna-td3",
        "td3",
        DICTIONARY_ACTORS["local"],
        "l0",
        dyna=True,
        defaults={
            "dyna_ratio": 8,
            "episodes": 24,
            "warmup_episodes": 8,
            "td3": {"actor_lr": 1e-3},
        },
    ),
)
_MEASURED_DEFAULTS = {
    "l0-local-td3": {"td3": {"actor_lr": 1e-3}},
    "l1-poly-ars": _SEARCH,
    "l1-local-ars": _SEARCH,
    "l0-poly-apg": {**_GRADIENT, "l0_penalty": 2e-3, "gate_settling": 0.5},
    "l0-local-apg": {**_GRADIENT, "l0_penalty": 2e-3, "gate_settling": 0.5},
    "l1-poly-apg": _GRADIENT,
    "l1-local-apg": _GRADIENT,
}


def _agents_of(algorithm: str) -> list[AgentSpec]:
    """The agents of ``algorithm``: its DNN (named after it), its variants, then its sparse laws
    ``l0-poly-<algorithm>``, ``l0-local-<algorithm>``, ``l1-poly-...``, ``l1-local-...``."""
    agent_cls, _ = ALGORITHMS[algorithm]
    agents = [AgentSpec(algorithm, algorithm)] if agent_cls.trains_mlp else []
    agents += _VARIANTS.get(algorithm, ())
    for sparsity in agent_cls.sparsities:
        for short, actor in DICTIONARY_ACTORS.items():
            name = f"{sparsity}-{short}-{algorithm}"
            defaults = _MEASURED_DEFAULTS.get(name, {})
            agents.append(AgentSpec(name, algorithm, actor, sparsity, defaults=defaults))
    return agents


#: Every agent by name, built from ``ALGORITHMS``:
#:
#: - the paper's four: ``td3``, ``td3-no-param``, ``l0-poly-td3``, ``l1-poly-td3``;
#: - ``td3-tuned``: the DNN TD3 a careful practitioner would run (observation and reward
#:   normalisation fitted on the warm-up data, gradient-norm clipping at 10, DDPG's near-zero
#:   output layer), so that no conclusion rests on an untuned baseline; ``td3-tuned-local``
#:   the same with a local critic (one 64-64 Q network shared by the actuators, each reading
#:   its nearest sensors: ``LocalQ``), the critic the DNN learns with on many actuators;
#: - ``td3-distilled`` / ``td3-distilled-l0``: the DNN TD3, then a sparse polynomial fitted to its
#:   deterministic actions afterwards (SINDy-RL's recipe; STLSQ via pysindy, or our L0
#:   regressor), evaluated as the policy;
#: - ``l0-local-td3`` / ``l1-local-td3``: one sparse law shared by every actuator, on the sensors
#:   around it and the parameter as it acts there (``LocalPolynomialActor``, the PDE's
#:   ``local_layout``): equivariant under the PDE's shifts by construction;
#: - ``l0-local-model-apg``: the shared law by gradients through a model identified first (a
#:   field model of a PDE, a sensor model of a task); ``l0-local-dyna-td3``: TD3's shared law
#:   on the true env with that model's episodes in its replay (Dyna);
#: - the same actors under DDPG, SAC and PPO (``ddpg``, ``l0-poly-ddpg``, ..., ``l1-local-ppo``).
#:
#: The order is the figures' colour order for the agents without a fixed colour.
AGENTS: Mapping[str, AgentSpec] = MappingProxyType(
    {spec.name: spec for algorithm in ALGORITHMS for spec in _agents_of(algorithm)}
)

#: What ``reproduce`` runs by default: the paper's four agents and the tuned DNN baseline.
REPRODUCE_AGENTS = ("td3", "td3-no-param", "l0-poly-td3", "l1-poly-td3", "td3-tuned")
#: The paper's training seeds.
SEEDS = (1, 7, 92, 256)


def seed_sequence(count: int) -> list[int]:
    """The first ``count`` training seeds: the paper's four (:data:`SEEDS`), then the smallest
    positive integers that are not among them (2, 3, 4, 5, 6, 8, ...), so that a study with
    more seeds contains the smaller one's runs."""
    if count < 1:
        raise ValueError(f"seeds: a count must be >= 1; got {count}")
    seeds = list(SEEDS[:count])
    candidate = 1
    while len(seeds) < count:
        if candidate not in SEEDS:
            seeds.append(candidate)
        candidate += 1
    return seeds


@dataclass(frozen=True)
class PruneConfig:
    """Pruning to a term budget, then fine-tuning (polynomial agents).

    Before the round that starts at ``at_episode`` (rounded up to whole rounds of ``num_envs``
    episodes) the terms are ranked by their contribution ``|xi| rms(Theta)`` on the states of
    deterministic rollouts of the current policy on the training grid; ``terms`` are kept (per
    actuator or in total), the mask is fixed and the gates are switched off. The remaining
    episodes fine-tune the kept coefficients with the same critic and algorithm, and model
    selection only considers the law of the final budget.

    With ``steps > 1`` the budget is reached gradually: step ``i`` (from 0) keeps
    ``terms * 2**(steps - 1 - i)`` terms (``steps=3, terms=5``: 20, then 10, then 5), the steps
    spread evenly over the fine-tuning rounds (``TrainConfig.prune_schedule``), so the kept
    coefficients adapt to each cut before the next one.
    """

    section: ClassVar[str] = "prune"

    terms: int = option(0, "Term budget the law is pruned to (0: no pruning).")
    per: str = option(
        "actuator", 'Where the budget applies: "actuator" (each actuator\'s law) or "total".'
    )
    at_episode: int = option(
        0, "Prune after this many training episodes (with terms: >= 1, < episodes)."
    )
    selection: str = option(
        "auto",
        'How the kept terms are chosen: "contribution", "greedy" or "auto" (the PDE\'s).',
    )
    """"contribution": the largest ``|xi| rms(Theta)`` on the ranking states, keeping their
    values; "greedy": forward selection on the unpruned actor's pre-activation on those states,
    then a least-squares refit (per actuator); "auto": the PDE's measured default
    (``presets.pde_auto``: ks contribution, cdr greedy)."""
    steps: int = option(1, "Pruning steps, each halving the budget down to terms (1: one cut).")

    def __post_init__(self) -> None:
        check_fields(
            self,
            f"{self.section}.",
            {
                "terms": (lambda v: 0 <= v <= MAX_PRUNE_TERMS, f"in [0, {MAX_PRUNE_TERMS}]"),
                "per": (lambda v: v in BUDGET_SCOPES, f"one of {list(BUDGET_SCOPES)}"),
                "at_episode": (lambda v: 0 <= v <= MAX_EPISODES, f"in [0, {MAX_EPISODES}]"),
                "selection": (
                    lambda v: v in ("auto", *SELECTIONS),
                    f"'auto' or one of {list(SELECTIONS)}",
                ),
                "steps": (lambda v: 1 <= v <= 20, "in [1, 20]"),
            },
        )

    def budgets(self) -> tuple[int, ...]:
        """The term budget of each step, ending with ``terms`` (empty without pruning)."""
        if not self.terms:
            return ()
        return tuple(self.terms * 2 ** (self.steps - 1 - i) for i in range(self.steps))


#: Sections of ``TrainConfig``: one of hyperparameters per algorithm, and pruning.
SECTIONS = {
    **{name: config_cls for name, (_, config_cls) in ALGORITHMS.items()},
    "prune": PruneConfig,
}


#: The groups of ``TrainConfig``'s fields (each field's ``metadata["group"]``; a section's
#: fields are in its field's group), in the order ``train --help`` shows them.
FIELD_GROUPS = (
    "PDE and layout",
    "agent",
    "policy",
    "training budget",
    "evaluation",
    "output",
    "pruning",
    "TD3",
    "DDPG",
    "SAC",
    "PPO",
    "ARS",
    "APG",
)


@dataclass(frozen=True)
class TrainConfig:
    """Everything that defines one training run (the run directory stores it resolved)."""

    env: str = option(
        "ks",
        'PDE: a registered name ("ks", "cdr", ...) or "module:Factory".',
        group="PDE and layout",
    )
    agent: str = option(
        "l0-poly-td3",
        "A key of AGENTS (e.g. td3, td3-no-param, l0-poly-td3, l1-poly-td3, td3-tuned).",
        group="agent",
    )
    seed: int = option(1, "Seed of everything random in the run.", group="agent")
    episodes: int = option(
        200, "Training episodes (each sub-env episode counts one).", group="training budget"
    )
    warmup_episodes: int = option(
        24,
        "Episodes with uniformly random actions before learning starts.",
        group="training budget",
    )
    num_envs: int = option(
        8,
        "Parallel sub-envs, each running one episode per round.",
        group="training budget",
    )
    schedule: str = option(
        "episode",
        'Gradient steps after each "episode" (the authors\') or after each vector "step".',
        group="training budget",
    )
    updates_per_episode: int = option(
        100, 'Gradient steps per collected episode (schedule "episode").', group="training budget"
    )
    updates_per_step: int = option(
        1, 'Gradient steps per vector step (schedule "step").', group="training budget"
    )
    max_episode_steps: int | None = option(
        None,
        "Episode length in control steps (None: the PDE's, 1000 on KS, 50 on CDR).",
        group="PDE and layout",
    )
    buffer_size: int = option(1_000_000, "Replay capacity in transitions.", group="agent")
    model_real_steps: int = option(
        2000,
        "Real control steps a model-based agent (*-model-*) spends identifying its model.",
        group="APG",  # its only agent is APG's: shown with APG's flags (--help-all)
    )
    """Eight episodes fit the field model, a ninth measures it (``sparsepolicy identify``);
    KS's terms come out within 0.3% from 2,000 (docs/models.md)."""
    model_degree: int = option(
        1,
        "Degree of an external task's sensor model (a PDE's field model has its own terms).",
        group="APG",
    )
    """Measured on KS as a black box (8 sensors): the true task's validation c1 over 8 seeds,
    mean 0.150 [0.121, 0.179] at degree 1 against 0.141 [0.105, 0.189] at 2, within each
    other's intervals; degree 2 squares observations that are a cosine and a sine, whose
    ``cos^2 + sin^2 = 1`` makes its library degenerate (the pendulum's model then blows up
    within 5 steps: docs/models.md)."""
    model_substeps: int | str = option(
        "auto",
        "Solver sub-steps per solver step of a PDE's field model ('auto': the fewest "
        "its sub-step control accepts on the data, else the count that takes the fewest "
        "over it, at most the solver's own).",
        group="APG",
    )
    """A field model holds the modes its control step resolves: on KS and 2-D KS its 3 and 4
    of CNAB2's 15 train the same laws as 15, in 0.83x and 0.75x ``fast``'s wall time from
    the identification on; Kolmogorov flow's 6 or 7 in 0.74x of its 15's (docs/models.md)."""
    model_delays: int = option(
        0,
        "Past observations and actions an external task's sensor model reads (its delay "
        "embedding).",
        group="APG",
    )
    """A few sensors of a PDE are not its state: their past stands in for the modes they
    miss (measured on KS as a black box: docs/models.md)."""
    model_refits: int = option(
        0,
        "Times a model-based agent refits its model while it trains, each time adding the "
        "episodes its law runs on the true env (SINDy-RL's loop).",
        group="APG",
    )
    """The refits split the rounds evenly (``TrainConfig.refit_rounds``). Each refit's data
    and model are written to the run directory (``models/``), and a resumed run reads them
    back."""
    dyna_ratio: int = option(
        0,
        "Rounds of model episodes a Dyna agent (*-dyna-*) adds to its replay after each real "
        "round (its updates count them as episodes too).",
        group="APG",
    )
    model_refit_steps: int = option(
        1000, "Real control steps of each refit's episodes on the true env.", group="APG"
    )
    init_from: str | None = option(
        None,
        "A finished l0-local-* or l1-local-* run whose selected law starts the actor.",
        group="agent",
    )
    """The source run is on this PDE or another of its family (ks -> ks-176); its law is
    rebuilt on this PDE's layout, and the warm-up episodes act with it and the agent's
    exploration noise instead of random actions. The critics start fresh, or are copied where
    the source run has this run's algorithm and sizes."""
    symmetry_replay: bool = option(
        False,
        "Replay transitions also under the layout's shift symmetries (off-policy agents).",
        group="agent",
    )
    """The symmetries are the shifts that map the layout's sensors, actuators and dynamics onto
    themselves, with their parameter maps (ks: L/4 with mu -> -mu), so the critic learns the
    symmetry too (docs/shared-laws.md)."""
    degree: int = option(
        3, "Polynomial degree of the dictionary (sparse-law and distilled agents).", group="policy"
    )
    parameter_degree: int | None = option(
        None,
        "Highest total degree of the PDE's parameters in a dictionary term (None: degree).",
        group="policy",
    )
    """None is the paper's; 1 keeps the law affine in the parameters (docs/shared-laws.md)."""
    local_window: int | str = option(
        "auto",
        "Nearest sensors each actuator's shared law sees (local agents), or \"auto\" (the PDE's).",
        group="PDE and layout",
    )
    """"auto": 3 for collocated sensors, its own and one neighbour each side; cdr 4, two on
    each side, as its sensors sit between the actuators; 5 on a 2-D grid that sets none, its
    own and the 4 nearest (``presets.GENERIC_2D_WINDOW``)."""
    l0_penalty: float = option(
        5e-4, "Weight of the expected L0 norm (l0-* agents).", group="policy"
    )
    l0_penalty_growth: float = option(
        1.0,
        "Geometric growth factor of the L0 weight from the end of the warm-up to the first "
        "pruning step or the last episode (1: constant).",
        group="policy",
    )
    """Then the weight stays. 1 is the paper's, 3 the measured choice for few-term laws
    (docs/few-term-laws.md)."""
    gate_settling: float = option(
        0.0,
        "Fraction of the episodes, at the end, over which the L0 gates move from sampled to "
        "the deterministic ones the law is exported with (0: sampled throughout).",
        group="APG",  # any l0 agent's, measured and on by default for APG's: shown with them
    )
    """Linearly, round by round, reaching the deterministic gates at the last round: the
    last round trains exactly the exported law (the deterministic gates' gradient taken
    straight through their clip). 0 is the paper's; the l0 gradient agents settle over the
    last half, their last round of four (measured on six PDEs: docs/algorithms.md, "Gates
    at export")."""
    l1_penalty: float = option(
        5e-3,
        "Weight of the L1 norm (l1-* agents but ARS: ars.shrinkage).",
        group="policy",
    )
    eval_every: int = option(
        40, "Training episodes between evaluations (0: only at the end).", group="evaluation"
    )
    eval_episodes: int = option(
        4, "Parameters per evaluation set (interpolation, extrapolation).", group="evaluation"
    )
    eval_noise: float = option(
        0.25, "Sensor-noise std of the noisy evaluation.", group="evaluation"
    )
    validation_episodes: int = option(
        8,
        "Parameters of the validation set, whose best clean return picks the run's actor.",
        group="evaluation",
    )
    """The validation parameters are inside the training box, off the grid, and disjoint from
    the test sets."""
    checkpoint_every: int = option(40, "Training episodes between checkpoints.", group="output")
    time_limit: str = option(
        "auto",
        'How the learner treats the time limit: "bootstrap", "terminal", "time-to-go" or "auto" '
        "(the PDE's).",
        group="agent",
    )
    """What each one means: :data:`TIME_LIMITS`; "auto" is the PDE's measured choice (ks
    bootstrap, cdr time-to-go). The env always reports a truncation."""
    device: str = option(
        "cpu",
        'Torch device where the agent learns ("cpu", "cuda", "cuda:1", "mps").',
        group="agent",
    )
    """Networks, optimisers and batches go there; the replay buffer stays in host memory.
    Checked when the run starts, so a config names a device the machine reading it may lack."""
    env_device: str = option(
        "cpu",
        'Torch device where the vector env steps the PDE ("cpu": the compiled kernels).',
        group="PDE and layout",
    )
    """A torch device runs the solvers' torch path, in float64: for thousands of envs on a
    GPU."""
    td3: TD3Config = field(
        default_factory=TD3Config,
        metadata={"help": "TD3 hyperparameters (the td3 agents).", "group": "TD3"},
    )
    ddpg: DDPGConfig = field(
        default_factory=DDPGConfig,
        metadata={"help": "DDPG hyperparameters (the ddpg agents).", "group": "DDPG"},
    )
    sac: SACConfig = field(
        default_factory=SACConfig,
        metadata={"help": "SAC hyperparameters (the sac agents).", "group": "SAC"},
    )
    ppo: PPOConfig = field(
        default_factory=PPOConfig,
        metadata={
            "help": "PPO hyperparameters (the ppo agents; PPO has no warm-up, replay or update "
            "schedule: it learns from each round's episodes).",
            "group": "PPO",
        },
    )
    ars: ARSConfig = field(
        default_factory=ARSConfig,
        metadata={
            "help": "Random-search hyperparameters (the ars agents, l1-poly-ars and "
            "l1-local-ars: no critic, no warm-up or replay; each round is num_envs = 2 x "
            "directions x parameters episodes).",
            "group": "ARS",
        },
    )
    apg: APGConfig = field(
        default_factory=APGConfig,
        metadata={
            "help": "Analytic-policy-gradient hyperparameters (the apg agents, l0-poly-apg, "
            "l0-local-apg, ...: no critic, no warm-up or replay; each round's num_envs "
            "episodes run through the differentiable solver, a gradient step per window).",
            "group": "APG",
        },
    )
    prune: PruneConfig = field(
        default_factory=PruneConfig,
        metadata={
            "help": "Pruning to a term budget, then fine-tuning (sparse-law agents).",
            "group": "pruning",
        },
    )

    def __post_init__(self) -> None:
        def at_least(low: int, high: int | None = None) -> Rule:
            if high is None:
                return (lambda v: v >= low, f">= {low}")
            return (lambda v: low <= v <= high, f"in [{low}, {high}]")

        check_fields(
            self,
            "",
            {
                "agent": (lambda v: v in AGENTS, f"one of {sorted(AGENTS)}"),
                "seed": at_least(0, 2**32 - 1),
                "schedule": (lambda v: v in ("episode", "step"), "'episode' or 'step'"),
                "episodes": at_least(1, MAX_EPISODES),
                "warmup_episodes": at_least(0, MAX_EPISODES),
                "num_envs": at_least(1, MAX_NUM_ENVS),
                "updates_per_episode": at_least(0, 10_000),
                "updates_per_step": at_least(0, 10_000),
                "max_episode_steps": (lambda v: v is None or 1 <= v <= 10**6, "None or >= 1"),
                "buffer_size": at_least(1, MAX_BUFFER),
                "degree": at_least(0, MAX_DEGREE),
                "parameter_degree": (
                    lambda v: v is None or (isinstance(v, int) and 0 <= v <= MAX_DEGREE),
                    f"None or an integer in [0, {MAX_DEGREE}]",
                ),
                "local_window": (
                    lambda v: v == "auto" or (isinstance(v, int) and 1 <= v <= 1024),
                    "'auto' or an integer in [1, 1024]",
                ),
                "l0_penalty": (lambda v: v >= 0, ">= 0"),
                "l0_penalty_growth": (lambda v: 0 < v <= 1e6, "in (0, 1e6]"),
                "gate_settling": (lambda v: 0 <= v <= 1, "in [0, 1]"),
                "l1_penalty": (lambda v: v >= 0, ">= 0"),
                "eval_every": at_least(0),
                "model_real_steps": at_least(64, 10_000_000),
                "model_degree": at_least(1, 3),
                "model_delays": at_least(0, 16),
                "model_substeps": (
                    lambda v: v == "auto" or (isinstance(v, int) and 1 <= v <= 64),
                    "'auto' or an integer in [1, 64]",
                ),
                "model_refits": at_least(0, 1000),
                "dyna_ratio": at_least(0, 1000),
                "model_refit_steps": at_least(8, 10_000_000),
                "eval_episodes": at_least(1, 10_000),
                "eval_noise": (lambda v: v >= 0, ">= 0"),
                "validation_episodes": at_least(1, 10_000),
                "checkpoint_every": at_least(0),
                "time_limit": (
                    lambda v: v in ("auto", *TIME_LIMITS),
                    f"'auto' or one of {list(TIME_LIMITS)}",
                ),
                "device": (_is_device_name, "a torch device name ('cpu', 'cuda', 'cuda:1', 'mps')"),
                "env_device": (_is_device_name, "a torch device name ('cpu', 'cuda', ...)"),
            },
        )
        entry = _env_entry(self.env)
        if entry.is_task:
            self._check_task_fields(entry.pde)
        if bool(self.dyna_ratio) != AGENTS[self.agent].dyna:
            raise ValueError(
                f"dyna_ratio must be >= 1 for a Dyna agent (*-dyna-*) and 0 for any other; "
                f"agent {self.agent!r}, got {self.dyna_ratio}"
            )
        if self.model_refits and not AGENTS[self.agent].model:
            raise ValueError(
                f"model_refits: agent {self.agent!r} learns on the true env, with no model to "
                f"refit (it needs a model-based agent, *-model-*); got {self.model_refits}"
            )
        if self.model_refits >= self.rounds:
            raise ValueError(
                f"model_refits must leave a round of training after each refit: at most "
                f"{self.rounds - 1} for episodes={self.episodes} (rounds of num_envs="
                f"{self.num_envs}); got {self.model_refits}"
            )
        if self.prune.terms:
            if not AGENTS[self.agent].has_law:
                raise ValueError(
                    f"prune.terms: agent {self.agent!r} has no sparse polynomial actor to prune "
                    "(pruning needs an l0-poly-*, l1-poly-*, l0-local-* or l1-local-* agent)"
                )
            if self.prune_selection == "greedy" and self.prune.per != "actuator":
                raise ValueError(
                    "prune.per must be 'actuator' with the greedy selection (it chooses terms "
                    f"per actuator); got {self.prune.per!r}"
                )
            steps = self.prune.steps
            if not 1 <= self.prune.at_episode or self.prune_round + steps > self.rounds:
                raise ValueError(
                    f"prune.at_episode must be >= 1 and leave at least one round of fine-tuning "
                    f"per step (prune.steps={steps}) before episodes={self.episodes} (rounds of "
                    f"num_envs={self.num_envs}); got {self.prune.at_episode}"
                )
        if self.l0_penalty_growth != 1.0 and AGENTS[self.agent].sparsity != "l0":
            raise ValueError(
                f"l0_penalty_growth: agent {self.agent!r} has no L0 penalty to grow (it needs "
                f"an l0-poly-* or l0-local-* agent); got {self.l0_penalty_growth}"
            )
        if self.gate_settling and AGENTS[self.agent].sparsity != "l0":
            raise ValueError(
                f"gate_settling: agent {self.agent!r} has no L0 gates to settle (it needs an "
                f"l0-poly-* or l0-local-* agent); got {self.gate_settling}"
            )
        if self.init_from is not None and not AGENTS[self.agent].shared_law:
            raise ValueError(
                f"init_from: agent {self.agent!r} has no shared law to start from a run (it "
                "needs an l0-local-* or l1-local-* agent)"
            )
        if self.algorithm == "ars" and self.num_envs % (2 * self.ars.directions):
            raise ValueError(
                f"num_envs must be a multiple of 2 x ars.directions = {2 * self.ars.directions} "
                f"(each direction's two laws run on the same parameters); got {self.num_envs}"
            )
        if self.symmetry_replay and ALGORITHMS[self.algorithm][0].collection != "replay":
            raise ValueError(
                f"symmetry_replay: agent {self.agent!r} learns from its own rollouts, not from "
                "a replay buffer (symmetry replay needs an off-policy agent: td3, ddpg, sac)"
            )
        if getattr(self.algorithm_config, "normalize", False) and self.warmup_episodes == 0:
            raise ValueError(
                "warmup_episodes must be >= 1 when normalize is on (agent "
                f"{self.agent!r}): the normalisation is fitted on the warm-up data"
            )

    def _check_task_fields(self, task) -> None:
        """Refuse what an external task cannot run: the solver's shift symmetries (symmetry
        replay), a device for the solver. (Gradients through it are refused when a run is
        built, ``require_buildable``: a law learned inside a sensor model by gradients is
        evaluated on the true task with this config.)"""
        if self.symmetry_replay:
            raise ValueError("symmetry_replay: " + str(task.refuse("the layout's symmetries")))
        if self.env_device != "cpu":
            raise ValueError(
                f"env_device must be 'cpu' on the external task {self.env!r} (its env steps "
                f"where it steps); got {self.env_device!r}"
            )

    @property
    def pde_entry(self) -> PDEEntry:
        """The registry entry of ``env``: the PDE and its gymnasium id."""
        return pde_entry(self.env)

    @property
    def algorithm(self) -> str:
        """The agent's algorithm, a key of ``SECTIONS``."""
        return AGENTS[self.agent].algorithm

    @property
    def rounds(self) -> int:
        """Collection rounds of the run: ``episodes / num_envs``, rounded up."""
        return -(-self.episodes // self.num_envs)

    @property
    def prune_round(self) -> int | None:
        """The round before which the actor is pruned (rounds done), ``None`` without pruning."""
        return -(-self.prune.at_episode // self.num_envs) if self.prune.terms else None

    @property
    def refit_rounds(self) -> tuple[int, ...]:
        """The rounds (done) before which a model-based agent refits its model: the
        ``model_refits`` split the rounds evenly."""
        n = self.model_refits
        return tuple(k * self.rounds // (n + 1) for k in range(1, n + 1))

    @property
    def prune_schedule(self) -> tuple[tuple[int, int], ...]:
        """``(round, budget)`` of each pruning step: the actor is pruned to ``budget`` before
        that round (rounds done). The steps split the fine-tuning rounds evenly."""
        if self.prune_round is None:
            return ()
        budgets = self.prune.budgets()
        tuning = self.rounds - self.prune_round
        return tuple(
            (self.prune_round + i * tuning // len(budgets), budget)
            for i, budget in enumerate(budgets)
        )

    def l0_penalty_at(self, episodes_done: int) -> float:
        """The L0 penalty of the round after ``episodes_done`` episodes (see
        ``l0_penalty_growth``): geometric from the end of the warm-up to the first pruning
        step (the last episode), then held."""
        start = self.warmup_episodes
        end = self.prune_schedule[0][0] * self.num_envs if self.prune_schedule else self.episodes
        progress = 1.0 if end <= start else min(max((episodes_done - start) / (end - start), 0), 1)
        return self.l0_penalty * self.l0_penalty_growth**progress

    def gate_settling_at(self, episodes_done: int) -> float:
        """How far the L0 gates have settled in the round after ``episodes_done`` episodes
        (see ``gate_settling``): 0 before the last ``gate_settling`` of the episodes, then
        linearly to 1 at the last round."""
        if not self.gate_settling:
            return 0.0
        start = (1.0 - self.gate_settling) * self.episodes
        last = self.episodes - self.num_envs
        if episodes_done >= last or last <= start:
            return 1.0 if episodes_done >= start else 0.0
        return min(max((episodes_done - start) / (last - start), 0.0), 1.0)

    @property
    def prune_selection(self) -> str:
        """``prune.selection`` with ``"auto"`` resolved for the run's PDE."""
        auto = self.prune.selection == "auto"
        return pde_auto(self.pde_entry)["prune_selection"] if auto else self.prune.selection

    @property
    def window(self) -> int:
        """``local_window`` with ``"auto"`` resolved for the run's PDE."""
        auto = self.local_window == "auto"
        return int(pde_auto(self.pde_entry)["local_window"] if auto else self.local_window)

    @property
    def learner_time_limit(self) -> str:
        """``time_limit`` with ``"auto"`` resolved for the run's PDE (one of ``TIME_LIMITS``)."""
        return (
            pde_auto(self.pde_entry)["time_limit"] if self.time_limit == "auto" else self.time_limit
        )

    @property
    def algorithm_config(self):
        """The hyperparameters the agent trains with: its section plus the agent's overrides."""
        section = getattr(self, self.algorithm)
        return replace(section, **AGENTS[self.agent].overrides)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-serialisable dict (``from_dict`` inverts it)."""
        out = asdict(self)
        for name in SECTIONS:
            out[name] = {k: list(v) if isinstance(v, tuple) else v for k, v in out[name].items()}
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], base: TrainConfig | None = None) -> TrainConfig:
        """Build from a (possibly partial) mapping over ``base`` (default: the defaults).

        Raises:
            ValueError: not a mapping, unknown keys (named) or invalid values.
        """
        if not isinstance(data, Mapping):
            raise ValueError(f"a config must be a mapping of fields; got {type(data).__name__}")
        base = base or cls()
        known = {f.name for f in fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"unknown config fields {sorted(unknown)}; known: {sorted(known)}")
        values = dict(data)
        for name, config_cls in SECTIONS.items():
            if name not in values:
                continue
            section = values[name]
            if not isinstance(section, Mapping):
                raise ValueError(f"{name} must be a mapping of {name} hyperparameters")
            section_fields = {f.name: f for f in fields(config_cls)}
            bad = set(section) - set(section_fields)
            if bad:
                raise ValueError(
                    f"unknown {name} fields {sorted(bad)}; known: {sorted(section_fields)}"
                )
            section = {
                k: tuple(v) if isinstance(v, list) and "tuple" in str(section_fields[k].type) else v
                for k, v in section.items()
            }
            values[name] = replace(getattr(base, name), **section)
        try:
            return replace(base, **values)
        except TypeError as err:  # pragma: no cover - replace only raises for unknown fields
            raise ValueError(str(err)) from err


def _is_device_name(value: Any) -> bool:
    """Whether ``value`` names a torch device (whether this machine has it is checked when a
    run starts, ``envs.check_device``)."""
    try:
        torch.device(value)
    except (RuntimeError, TypeError):
        return False
    return isinstance(value, str)


def _env_entry(env: str) -> PDEEntry:
    """The registry entry of the config field ``env`` (its ``auto`` keys checked), or an error
    naming the field."""
    try:
        entry = pde_entry(env)
        pde_auto(entry)
    except ValueError as err:
        raise ValueError(f"env: {err}") from err
    return entry


def _preset_fields(name: str, env: str) -> dict[str, Any]:
    """The config fields of the preset ``name`` of the PDE ``env``, or an error naming them."""
    presets = pde_presets(_env_entry(env))
    if name not in presets:
        raise ValueError(f"preset must be one of {sorted(presets)} for {env}; got {name!r}")
    return presets[name]


def agent_spec(spec: str) -> tuple[str, str | None]:
    """An agent of a sweep, ``"agent"`` or ``"agent@preset"`` (that agent under its own
    preset, e.g. ``l0-local-apg@fast`` beside the study's ``default`` TD3 runs): the agent
    and the preset, None for the sweep's."""
    agent, at, own = spec.partition("@")
    if at and not own:
        raise ValueError(f"agents: {spec!r} names no preset after '@' (e.g. l0-local-apg@fast)")
    return agent, own or None


def preset_agent(name: str, env: str) -> str | None:
    """The agent that the preset ``name`` of the PDE ``env`` trains (``fast``: its measured
    quickest law), or None for a preset that leaves the agent to the user."""
    return _preset_fields(name, env).get("agent")


def preset(name: str, env: str, **overrides: Any) -> TrainConfig:
    """The preset ``name`` ("smoke", "default", "fast", "paper", or one of the PDE's own) of
    the PDE ``env`` (``presets.pde_presets``), then the agent's measured ``defaults``
    (``AGENTS``), then ``overrides`` (which win: a flag the user sets is never replaced).
    Under "smoke" an agent whose defaults set its own round size (``num_envs``: the
    critic-free trainers' population or batch of rollouts) runs two of its rounds, not its
    measured budget; another agent's measured ``episodes`` and ``warmup_episodes`` give way
    to smoke's.

    An ``agent`` of None in ``overrides`` means "not given". A preset that names its agent
    (``fast``) is measured for that agent only, so another agent is refused.
    """
    fields_ = _preset_fields(name, env)
    own_agent = fields_.get("agent")
    if overrides.get("agent") is None:
        overrides.pop("agent", None)
    agent = overrides.get("agent", own_agent or TrainConfig.agent)
    if own_agent is not None and agent != own_agent:
        raise ValueError(
            f"agent: the preset {name!r} of {env} trains {own_agent!r} (the budget measured "
            f"for it); got {agent!r}: leave the agent out, or choose another preset "
            "(default, paper)"
        )
    # one config from the three, checked once (the agent's defaults may be what makes the
    # preset valid for it: ARS's num_envs)
    merged = {"env": env, **fields_, "agent": agent}
    defaults = dict(AGENTS[agent].defaults) if agent in AGENTS else {}  # else refused below
    if name == "smoke" and "num_envs" in defaults:  # an agent's own rounds: two of them
        rounds = 2 * defaults["num_envs"]
        defaults |= {"episodes": rounds, "eval_every": rounds, "checkpoint_every": rounds}
    elif name == "smoke":  # an agent's measured budget (Dyna's) gives way to smoke's
        defaults = {k: v for k, v in defaults.items() if k not in ("episodes", "warmup_episodes")}
    for values in (defaults, overrides):
        for key, value in values.items():
            nested = isinstance(value, Mapping) and isinstance(merged.get(key), Mapping)
            merged[key] = {**merged[key], **value} if nested else value
    return TrainConfig.from_dict(merged)


def run_label(config: TrainConfig) -> str:
    """The agent, with ``+sym`` for a run with symmetry replay and ``+prune<K>``
    (``+prune<K>total``) for a run pruned to a term budget: how results, reports and sweep
    directories tell the variants apart."""
    label = config.agent + ("+sym" if config.symmetry_replay else "")
    if not config.prune.terms:
        return label
    scope = "" if config.prune.per == "actuator" else "total"
    return f"{label}+prune{config.prune.terms}{scope}"


#: The fields of the first ``config.json`` format: every stored config holds them, so one that
#: lacks any is broken (a ``{}`` is refused, never read as the defaults). A field added since
#: then is optional in a stored config and takes its default there: a new field needs no entry
#: anywhere, only a default that means what runs written before it did (``l0_penalty_growth``
#: 1: a constant penalty; ``device`` "cpu"; ``parameter_degree`` None: no cap; ...).
FIRST_FORMAT_FIELDS = frozenset(
    {
        "env",
        "agent",
        "seed",
        "episodes",
        "warmup_episodes",
        "num_envs",
        "schedule",
        "updates_per_episode",
        "updates_per_step",
        "max_episode_steps",
        "buffer_size",
        "degree",
        "l0_penalty",
        "l1_penalty",
        "eval_every",
        "eval_episodes",
        "eval_noise",
        "validation_episodes",
        "checkpoint_every",
        "time_limit",
        "td3",
        "ddpg",
        "sac",
        "ppo",
        "prune",
    }
)


def read_run_config(run_dir: str | Path) -> TrainConfig:
    """The config a run stored in ``run_dir/config.json``: a complete, valid ``TrainConfig``.

    A field of :data:`FIRST_FORMAT_FIELDS` that the file lacks is an error; any other missing
    field (a section's too) takes its default.

    Raises:
        ValueError: the file is missing, not JSON, or not a mapping of every field (a
            ``config.json`` of ``{}`` or ``[]`` is refused, never read as the defaults).
    """
    path = Path(run_dir) / "config.json"
    if not path.is_file():
        raise ValueError(f"{run_dir} is not a run directory (no config.json)")
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ValueError(f"{path} is not valid JSON: {err}") from err
    if not isinstance(data, Mapping):
        raise ValueError(f"{path} must hold a mapping of config fields; got {type(data).__name__}")
    missing = sorted(FIRST_FORMAT_FIELDS - set(data))
    if missing:
        raise ValueError(f"{path} lacks the config fields {missing}")
    return TrainConfig.from_dict(data)


def load_config(path: str | Path, base: TrainConfig | None = None) -> TrainConfig:
    """Read a YAML (``.yaml``/``.yml``), TOML (``.toml``) or JSON (``.json``) config file."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"config file {path} does not exist")
    text = path.read_text()
    try:
        if path.suffix in (".yaml", ".yml"):
            data = yaml.safe_load(text) or {}
        elif path.suffix == ".toml":
            data = tomllib.loads(text)
        elif path.suffix == ".json":
            data = json.loads(text)
        else:
            raise ValueError(f"config file must be .yaml, .yml, .toml or .json; got {path.name}")
    except (yaml.YAMLError, tomllib.TOMLDecodeError, json.JSONDecodeError) as err:
        raise ValueError(f"cannot parse config file {path}: {err}") from err
    if not isinstance(data, Mapping):
        raise ValueError(f"config file {path} must hold a mapping of fields")
    return TrainConfig.from_dict(data, base)
