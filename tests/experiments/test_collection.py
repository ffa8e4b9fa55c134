"""Collection, one interface with four implementations: each algorithm declares which one feeds
it, and a run written before collection had its own module still resumes to the same files."""

import numpy as np
import pytest
import torch

from sparsepolicy.agents import ALGORITHMS, ReplayBuffer
from sparsepolicy.envs import layout_symmetries
from sparsepolicy.experiments import preset, train
from sparsepolicy.experiments.collect import (
    COLLECTIONS,
    GradientCollection,
    ReplayCollection,
    RolloutCollection,
    SearchCollection,
)
from sparsepolicy.experiments.config import run_label
from sparsepolicy.experiments.runs import load_checkpoint, save_checkpoint
from sparsepolicy.experiments.train import _Run


@pytest.mark.parametrize(
    ("algorithm", "collection"),
    [
        ("td3", ReplayCollection),
        ("ddpg", ReplayCollection),
        ("sac", ReplayCollection),
        ("ppo", RolloutCollection),
        ("ars", SearchCollection),
        ("apg", GradientCollection),
    ],
)
def test_each_algorithm_declares_the_collection_that_feeds_it(algorithm, collection):
    agent_cls, _ = ALGORITHMS[algorithm]
    assert COLLECTIONS[agent_cls.collection] is collection


def test_a_ppo_checkpoint_with_the_replay_buffer_of_earlier_versions_resumes_exactly(tmp_path):
    """Before collection was split out, every run's checkpoint held a (for PPO, empty) replay
    buffer; such a checkpoint still resumes, and to the same files as an uninterrupted run."""
    config = preset("smoke", "cdr", agent="l0-poly-ppo", episodes=24, checkpoint_every=8)
    reference = train(config, tmp_path / "reference")
    run = train(config, tmp_path / "run", stop_after_rounds=1)
    state = load_checkpoint(run / "checkpoint.pt")
    assert state["buffer"] == {}  # what a rollout collection keeps between rounds
    empty = ReplayBuffer(12, 8, config.buffer_size).state_dict()  # as earlier versions wrote it
    state["buffer"] = {k: torch.from_numpy(v) for k, v in empty.items()}
    save_checkpoint(run / "checkpoint.pt", state)
    train(config, run, resume=True)
    for name in ("metrics.csv", "eval.csv", "actor.safetensors", "equations.txt"):
        assert (run / name).read_bytes() == (reference / name).read_bytes(), name


def test_non_finite_actions_are_reported_as_diverged_training_not_as_the_envs_input():
    config = preset("smoke", "cdr", agent="l0-poly-td3", warmup_episodes=0)
    run = _Run(config)
    with torch.no_grad():
        for p in run.agent.actor.parameters():
            p.fill_(float("nan"))
    with pytest.raises(ValueError, match="training diverged after 0 episodes: the policy's"):
        run.collect()


def test_symmetry_replay_stores_each_transition_under_every_layout_symmetry():
    config = preset("smoke", "ks", agent="l0-local-td3", symmetry_replay=True, episodes=8)
    run = _Run(config)
    group = layout_symmetries(run.pde)  # the identity, then the images the replay adds
    assert group[0].offset == (0,) and len(group) == 4
    assert [g.offset for g in run.collection.images] == [g.offset for g in group[1:]]
    run.collect()
    buffer = run.collection.buffer
    n = len(buffer)
    steps = config.num_envs * config.max_episode_steps
    assert n == len(group) * steps
    # stored per vector step: the real rows, then each image of them
    rows = config.num_envs
    real = slice(0, rows)
    for k, g in enumerate(group):
        block = slice(k * rows, (k + 1) * rows)
        np.testing.assert_array_equal(buffer.obs[block], g.observations(buffer.obs[real]))
        np.testing.assert_array_equal(buffer.action[block], g.actions(buffer.action[real]))
        np.testing.assert_array_equal(buffer.reward[block], buffer.reward[real])
    plain = _Run(preset("smoke", "ks", agent="l0-local-td3", episodes=8))
    plain.collect()
    assert len(plain.collection.buffer) == steps


def test_symmetry_replay_is_refused_where_it_cannot_act():
    with pytest.raises(
        ValueError, match="symmetry_replay: agent 'l0-poly-ppo' learns from its own"
    ):
        preset("smoke", "cdr", agent="l0-poly-ppo", symmetry_replay=True)
    config = preset("smoke", "burgers", agent="td3", symmetry_replay=True)
    with pytest.raises(
        ValueError, match="symmetry_replay: the PDE 'burgers' has no shift symmetry"
    ):
        _Run(config)


def test_a_symmetry_replay_run_is_labelled_and_resumes_exactly(tmp_path):
    config = preset(
        "smoke", "ks", agent="td3", symmetry_replay=True, episodes=16, checkpoint_every=8
    )
    assert run_label(config) == "td3+sym"
    reference = train(config, tmp_path / "reference")
    run = train(config, tmp_path / "run", stop_after_rounds=1)
    train(config, run, resume=True)
    for name in ("metrics.csv", "eval.csv", "actor.safetensors"):
        assert (run / name).read_bytes() == (reference / name).read_bytes(), name
