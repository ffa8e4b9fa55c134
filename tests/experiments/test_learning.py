"""End-to-end: short KS training runs learn (l0-poly-td3, whose policy gets sparser, and the
shared law with the local critic), and the gradient law on Fisher-KPP exports what controlled
in training."""

import csv

import numpy as np
import pytest

from sparsepolicy.envs import KS_PARAMETERS
from sparsepolicy.experiments import preset, run_policy, train
from sparsepolicy.experiments.evaluate import evaluate_run, evaluation_sets
from sparsepolicy.policies import load_actor


def test_l0_poly_td3_beats_zero_action_and_prunes(tmp_path):
    # The default preset with a 10x shorter budget (80 episodes, about 40 s) and a higher actor
    # learning rate (1e-3) so that gates reach exact zeros within it.
    config = preset(
        "default",
        "ks",
        agent="l0-poly-td3",
        episodes=80,
        eval_every=0,
        eval_episodes=4,
        td3={"actor_lr": 1e-3},
    )
    run = train(config, tmp_path / "run")
    rows = evaluate_run(run)
    sets = evaluation_sets(KS_PARAMETERS, 4)
    for set_name, mu in sets.items():
        zero = run_policy(
            "sparsepolicy/KuramotoSivashinsky-v0",
            lambda obs: np.zeros((obs.shape[0], 8), np.float32),
            mu,
        )
        learned = np.mean([r["c1"] for r in rows if r["set"] == set_name and r["noise"] == 0.0])
        assert learned < 0.7 * zero["c1"].mean(), (set_name, learned, zero["c1"].mean())
    # real pruning, not one closed gate: measured 340 of the 1,760 terms left at episode 80
    # (seed 1), so at least half of the gates must be closed
    actor = load_actor(run / "actor.safetensors")
    assert actor.active_terms().count < 0.5 * 220 * 8


def test_a_shared_law_learns_with_the_local_critic(tmp_path):
    # Without the means over the actuators the local critic taught this law (seed 92) to
    # saturate, c1 837 after 80 episodes; with them 0.042 (docs/shared-laws.md).
    config = preset(
        "default",
        "ks",
        agent="l0-local-td3",
        seed=92,
        episodes=80,
        eval_every=0,
        eval_episodes=4,
        td3={"critic": "local", "critic_hidden": (64, 64)},
    )
    rows = evaluate_run(train(config, tmp_path / "run"))
    zero = run_policy(
        "sparsepolicy/KuramotoSivashinsky-v0",
        lambda obs: np.zeros((obs.shape[0], 8), np.float32),
        evaluation_sets(KS_PARAMETERS, 4)["interpolation"],
    )
    learned = np.mean([r["c1"] for r in rows if r["set"] == "interpolation" and r["noise"] == 0])
    assert learned < 0.1 * zero["c1"].mean(), (learned, zero["c1"].mean())


def fisher_kpp_gradient_run(tmp_path, **overrides):
    """``l0-local-apg``'s default run on Fisher-KPP: its last training round's c1 and active
    terms (``metrics.csv``) and its exported law's mean validation c1 (``eval.csv``)."""
    config = preset("default", "fisher-kpp", agent="l0-local-apg", **overrides)
    run = train(config, tmp_path / f"settling-{config.gate_settling}")
    last = list(csv.DictReader(open(run / "metrics.csv")))[-1]
    validation = [
        float(r["c1"]) for r in csv.DictReader(open(run / "eval.csv")) if r["set"] == "validation"
    ]
    return float(last["c1"]), int(last["active_terms"]), float(np.mean(validation))


#: Fisher-KPP's zero action, mean validation c1 (eval.csv of any run).
FISHER_KPP_ZERO = 0.575


def test_the_gradient_law_that_controls_in_training_is_the_law_exported(tmp_path):
    """The gates settle onto the deterministic ones over the last round (``gate_settling``
    0.5, the gradient agents' default): that round trains the exported law itself, and the
    law exported controls as it did there."""
    trained_c1, terms, exported_c1 = fisher_kpp_gradient_run(tmp_path)
    assert terms > 0
    assert trained_c1 < 0.5 * FISHER_KPP_ZERO and exported_c1 < 0.05 * FISHER_KPP_ZERO


@pytest.mark.slow
def test_with_sampled_gates_throughout_the_controlling_law_exports_as_the_zero_action(tmp_path):
    """The gap the settling closes: sampled to the end, every gate sits at its lower bound,
    open 5% of the time with coefficients near 2, so the training episodes are controlled and
    the deterministic law is 0."""
    trained_c1, terms, exported_c1 = fisher_kpp_gradient_run(tmp_path, gate_settling=0.0)
    assert trained_c1 < 0.2 * FISHER_KPP_ZERO
    assert terms == 0 and exported_c1 == pytest.approx(FISHER_KPP_ZERO, rel=0.01)
