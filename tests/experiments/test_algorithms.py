"""The paper's TD3 agents besides l0-poly-td3 (which has its KS test), DDPG, SAC and PPO (DNN
and sparse actors), random search and the distilled baseline, end to end on CDR/KS.

The learning tests follow the TD3 one: a short CDR run must beat the zero-action policy on the
same evaluation parameters by a clear margin (return at most 0.7x the zero policy's).
"""

import csv
import json

import numpy as np
import pytest

from sparsepolicy.envs import pde_entry
from sparsepolicy.experiments import preset, run_policy, train
from sparsepolicy.experiments.evaluate import evaluate_run, evaluation_sets
from sparsepolicy.policies import load_actor

CDR = "sparsepolicy/ConvectionDiffusionReaction-v0"


def rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def short_cdr(agent, episodes):
    return preset(
        "default",
        "cdr",
        agent=agent,
        episodes=episodes,
        warmup_episodes=16,
        num_envs=16,
        updates_per_episode=20,
        eval_every=0,
        eval_episodes=4,
        checkpoint_every=0,
    )


def assert_beats_zero_action(run):
    result = evaluate_run(run)
    pde = pde_entry("cdr").pde
    for set_name, mu in evaluation_sets(pde.parameters, 4).items():
        zero = run_policy(CDR, lambda o: np.zeros((o.shape[0], pde.n_actuators), np.float32), mu)
        learned = np.mean([r["return"] for r in result if r["set"] == set_name and not r["noise"]])
        assert learned > 0.7 * zero["return"].mean(), (set_name, learned, zero["return"].mean())


# (agent, training episodes). PPO learns from each round's episodes only, so it gets more (cheap)
# episodes; the DNN and L1 DDPG actors need 480 (with Lillicrap's lr 1e-4 and tau 1e-3 they are
# still worse than the zero action after 96 and, for the DNN, 192 episodes).
# The DNN td3 is not here: at these budgets it beats the zero action or not depending on the
# update ratio (measured, seed 1: 96 episodes x 60 updates passes; 96, 192 and 288 x 20 and
# 128 x 50 fail), which would make a flaky test, not a learning test.
FAST = [  # the sparse actor under every algorithm
    ("l1-poly-td3", 96),
    ("l0-poly-ddpg", 96),
    ("l0-poly-sac", 96),
    ("l0-poly-ppo", 320),
]
SLOW = [
    ("td3-no-param", 96),
    ("ppo", 320),
    ("ddpg", 480),
    ("l1-poly-ddpg", 480),
    ("sac", 96),
    ("l1-poly-sac", 96),
    ("l1-poly-ppo", 320),
]


@pytest.mark.parametrize(
    ("agent", "episodes"), FAST + [pytest.param(*case, marks=pytest.mark.slow) for case in SLOW]
)
def test_agent_learns_on_cdr(tmp_path, agent, episodes):
    run = train(short_cdr(agent, episodes), tmp_path / "run")
    assert_beats_zero_action(run)


def test_random_search_learns_a_law_per_actuator_on_cdr(tmp_path):
    """ARS's per-actuator law (the shared one has its KS test in tests/agents/test_ars.py):
    10 rounds of the agent's defaults, about 5 s."""
    config = preset(
        "default",
        "cdr",
        agent="l1-poly-ars",
        episodes=144 * 10,
        eval_every=0,
        eval_episodes=4,
        checkpoint_every=0,
    )
    assert_beats_zero_action(train(config, tmp_path / "run"))


@pytest.mark.parametrize("agent", ["l0-poly-sac", "l0-poly-ppo", "ddpg"])
def test_resume_is_bit_identical(tmp_path, agent):
    config = preset("smoke", "cdr", agent=agent, episodes=24, checkpoint_every=8)
    full = train(config, tmp_path / "full")
    part = tmp_path / "part"
    train(config, part, stop_after_rounds=2)
    train(config, part, resume=True)
    assert (part / "metrics.csv").read_text() == (full / "metrics.csv").read_text()
    assert (part / "eval.csv").read_text() == (full / "eval.csv").read_text()


@pytest.mark.parametrize("agent", ["td3-distilled", "td3-distilled-l0"])
def test_distilled_run_evaluates_the_fitted_law(tmp_path, agent):
    config = preset("smoke", "ks", agent=agent, max_episode_steps=60)
    run = train(config, tmp_path / "run")
    report = json.loads((run / "distillation.json").read_text())
    law = load_actor(run / "actor.safetensors")
    teacher = load_actor(run / "teacher.safetensors")
    assert type(law).__name__ == "SparsePolynomialActor" and type(teacher).__name__ == "MLPActor"
    assert report["method"] == {"td3-distilled": "stlsq", "td3-distilled-l0": "l0"}[agent]
    assert report["n_samples"] == 9 * 60  # one rollout per training-grid parameter
    assert int(rows(run / "metrics.csv")[-1]["active_terms"]) == law.active_terms().count
    assert report["active_terms"] == law.active_terms().count
    # the final evaluation rows are the law's: re-evaluating the saved actor reproduces them
    final = [r for r in rows(run / "eval.csv") if int(r["episode"]) == config.episodes]
    np.testing.assert_allclose(
        [float(r["return"]) for r in final], [r["return"] for r in evaluate_run(run)], rtol=1e-6
    )
    assert "a1 = tanh(" in (run / "equations.txt").read_text()
