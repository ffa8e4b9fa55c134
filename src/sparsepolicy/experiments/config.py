"""Typed, validated training configuration with presets, loadable from YAML / TOML / JSON."""

from __future__ import annotations

import dataclasses
import json
import tomllib
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import yaml

from sparsepolicy.agents import TD3Config

__all__ = ["AGENTS", "ENVS", "PRESETS", "TrainConfig", "load_config", "preset"]

#: CLI names of the PDEs -> registered gymnasium ids.
ENVS = {
    "ks": "sparsepolicy/KuramotoSivashinsky-v0",
    "cdr": "sparsepolicy/ConvectionDiffusionReaction-v0",
}

#: The agents: which actor, whether it sees the parameter, and for ``td3-tuned`` the settings
#: that override ``TrainConfig.td3`` plus the actor's output-layer init. The first four are the
#: paper's; ``td3-tuned`` is the DNN TD3 a careful practitioner would run (observation and reward
#: normalisation fitted on the warm-up data, gradient-norm clipping at 10, DDPG's near-zero
#: output layer), so that no conclusion rests on an untuned baseline.
AGENTS: dict[str, dict[str, Any]] = {
    "td3": {"actor": "mlp", "observe_mu": True},
    "td3-no-param": {"actor": "mlp", "observe_mu": False},
    "l0-poly-td3": {"actor": "sparse_polynomial", "sparsity": "l0", "observe_mu": True},
    "l1-poly-td3": {"actor": "sparse_polynomial", "sparsity": "l1", "observe_mu": True},
    "td3-tuned": {
        "actor": "mlp",
        "observe_mu": True,
        "init_bound": 3e-3,
        "td3": {"normalize": True, "max_grad_norm": 10.0},
    },
}


@dataclass(frozen=True)
class TrainConfig:
    """Everything that defines one training run (the run directory stores it resolved)."""

    env: str = "ks"
    """PDE: "ks" or "cdr"."""
    agent: str = "l0-poly-td3"
    """One of td3, td3-no-param, l0-poly-td3, l1-poly-td3, td3-tuned (see ``AGENTS``)."""
    seed: int = 1
    """Seed of everything random in the run."""
    episodes: int = 200
    """Training episodes (each sub-env episode counts one)."""
    warmup_episodes: int = 24
    """Episodes with uniformly random actions before learning starts."""
    num_envs: int = 8
    """Parallel sub-envs collecting in lockstep."""
    schedule: str = "episode"
    """"episode": after each collected episode, updates_per_episode gradient steps (authors');
    "step": updates_per_step gradient steps after every vector step."""
    updates_per_episode: int = 100
    """Gradient steps per collected episode (schedule "episode")."""
    updates_per_step: int = 1
    """Gradient steps per vector step (schedule "step")."""
    max_episode_steps: int | None = None
    """Episode length in control steps (None: the PDE's, 1000 KS / 50 CDR)."""
    buffer_size: int = 1_000_000
    """Replay capacity in transitions."""
    degree: int = 3
    """Polynomial degree of the dictionary (polynomial agents)."""
    l0_penalty: float = 5e-4
    """Weight of the expected L0 norm (l0-poly-td3)."""
    l1_penalty: float = 5e-3
    """Weight of the L1 norm (l1-poly-td3)."""
    eval_every: int = 40
    """Evaluate every this many training episodes (0: only at the end)."""
    eval_episodes: int = 4
    """Parameters per evaluation set (interpolation, extrapolation)."""
    eval_noise: float = 0.25
    """Sensor-noise std of the noisy evaluation."""
    checkpoint_every: int = 40
    """Checkpoint every this many training episodes."""
    td3: TD3Config = field(default_factory=TD3Config)
    """TD3 hyperparameters."""

    def __post_init__(self) -> None:
        def need(name: str, ok: bool, allowed: str) -> None:
            if not ok:
                raise ValueError(f"{name} must be {allowed}; got {getattr(self, name)!r}")

        need("env", self.env in ENVS, f"one of {sorted(ENVS)}")
        need("agent", self.agent in AGENTS, f"one of {sorted(AGENTS)}")
        need("schedule", self.schedule in ("episode", "step"), "'episode' or 'step'")
        for name in ("episodes", "num_envs", "buffer_size"):
            need(name, isinstance(getattr(self, name), int) and getattr(self, name) >= 1, ">= 1")
        for name in (
            "warmup_episodes",
            "updates_per_episode",
            "updates_per_step",
            "degree",
            "eval_every",
            "checkpoint_every",
        ):
            need(name, isinstance(getattr(self, name), int) and getattr(self, name) >= 0, ">= 0")
        need("eval_episodes", self.eval_episodes >= 1, ">= 1")
        need("seed", isinstance(self.seed, int) and self.seed >= 0, "an integer >= 0")
        need(
            "max_episode_steps",
            self.max_episode_steps is None or self.max_episode_steps >= 1,
            "None or >= 1",
        )
        for name in ("l0_penalty", "l1_penalty", "eval_noise"):
            need(name, getattr(self, name) >= 0, ">= 0")
        if not isinstance(self.td3, TD3Config):
            raise ValueError("td3 must be a TD3Config")
        if self.agent_td3.normalize and self.warmup_episodes == 0:
            raise ValueError(
                "warmup_episodes must be >= 1 when td3.normalize is on (agent "
                f"{self.agent!r}): the normalisation is fitted on the warm-up data"
            )

    @property
    def agent_td3(self) -> TD3Config:
        """The TD3 hyperparameters the agent trains with: ``td3`` plus the agent's overrides."""
        return replace(self.td3, **AGENTS[self.agent].get("td3", {}))

    def to_dict(self) -> dict[str, Any]:
        """A JSON-serialisable dict (``from_dict`` inverts it)."""
        out = asdict(self)
        out["td3"]["critic_hidden"] = list(self.td3.critic_hidden)
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], base: TrainConfig | None = None) -> TrainConfig:
        """Build from a (possibly partial) mapping over ``base`` (default: the defaults).

        Raises:
            ValueError: unknown keys (named) or invalid values.
        """
        base = base or cls()
        known = {f.name for f in fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"unknown config fields {sorted(unknown)}; known: {sorted(known)}")
        values = dict(data)
        if "td3" in values:
            td3 = values["td3"]
            if not isinstance(td3, Mapping):
                raise ValueError("td3 must be a mapping of TD3 hyperparameters")
            td3_known = {f.name for f in fields(TD3Config)}
            bad = set(td3) - td3_known
            if bad:
                raise ValueError(f"unknown td3 fields {sorted(bad)}; known: {sorted(td3_known)}")
            td3 = dict(td3)
            if "critic_hidden" in td3:
                td3["critic_hidden"] = tuple(td3["critic_hidden"])
            values["td3"] = replace(base.td3, **td3)
        try:
            return replace(base, **values)
        except TypeError as err:  # pragma: no cover - replace only raises for unknown fields
            raise ValueError(str(err)) from err


# Presets. "smoke": seconds, for tests. "default": a laptop run that shows the paper's effect
# (sized so 4 agents x 4 seeds of KS fit in 90 minutes on 2 cores). "paper": the authors' budget.
PRESETS: dict[str, dict[str, dict[str, Any]]] = {
    "smoke": {
        "ks": {
            "episodes": 16,
            "warmup_episodes": 8,
            "num_envs": 8,
            "max_episode_steps": 25,
            "updates_per_episode": 10,
            "eval_every": 0,
            "eval_episodes": 2,
            "checkpoint_every": 8,
            "buffer_size": 20_000,
        },
        "cdr": {
            "episodes": 16,
            "warmup_episodes": 8,
            "num_envs": 8,
            "updates_per_episode": 10,
            "eval_every": 0,
            "eval_episodes": 2,
            "checkpoint_every": 8,
            "buffer_size": 20_000,
        },
    },
    "default": {
        "ks": {"episodes": 200, "warmup_episodes": 24, "num_envs": 8, "eval_every": 40},
        "cdr": {
            "episodes": 800,
            "warmup_episodes": 80,
            "num_envs": 16,
            "eval_every": 160,
            "checkpoint_every": 160,
        },
    },
    "paper": {
        "ks": {
            "episodes": 10_000,
            "warmup_episodes": 500,
            "num_envs": 8,
            "eval_every": 100,
            "checkpoint_every": 100,
        },
        "cdr": {
            "episodes": 10_000,
            "warmup_episodes": 500,
            "num_envs": 8,
            "eval_every": 100,
            "checkpoint_every": 100,
        },
    },
}


def preset(name: str, env: str, **overrides: Any) -> TrainConfig:
    """The preset ``name`` ("smoke", "default", "paper") for ``env``, with overrides."""
    if name not in PRESETS:
        raise ValueError(f"preset must be one of {sorted(PRESETS)}; got {name!r}")
    if env not in ENVS:
        raise ValueError(f"env must be one of {sorted(ENVS)}; got {env!r}")
    return TrainConfig.from_dict({"env": env, **PRESETS[name][env], **overrides})


def load_config(path: str | Path, base: TrainConfig | None = None) -> TrainConfig:
    """Read a YAML (``.yaml``/``.yml``), TOML (``.toml``) or JSON (``.json``) config file."""
    path = Path(path)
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


def field_help() -> dict[str, str]:
    """Field docstrings (for the CLI help), from the source of :class:`TrainConfig`."""
    import inspect

    source = inspect.getsource(TrainConfig)
    out: dict[str, str] = {}
    for f in dataclasses.fields(TrainConfig):
        marker = f"    {f.name}:"
        start = source.find(marker)
        doc_start = source.find('"""', start) + 3
        out[f.name] = " ".join(source[doc_start : source.find('"""', doc_start)].split())
    return out
