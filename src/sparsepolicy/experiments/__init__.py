"""Experiments: configuration, training, evaluation protocol, run directories."""

from sparsepolicy.experiments.build import build_agent
from sparsepolicy.experiments.config import AGENTS, TrainConfig, load_config, preset
from sparsepolicy.experiments.evaluate import evaluation_sets, run_policy
from sparsepolicy.experiments.train import train

__all__ = [
    "AGENTS",
    "TrainConfig",
    "build_agent",
    "evaluation_sets",
    "load_config",
    "preset",
    "run_policy",
    "train",
]
