"""Experiments: configuration, training, evaluation protocol, run directories."""

from sparsepolicy.experiments.config import AGENTS, TrainConfig, load_config, preset
from sparsepolicy.experiments.evaluate import evaluation_sets, run_policy
from sparsepolicy.experiments.train import build_agent, train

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
