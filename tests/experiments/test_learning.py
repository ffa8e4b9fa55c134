"""End-to-end: short KS training runs learn (l0-poly-td3, whose policy gets sparser, and the
shared law with the local critic)."""

import numpy as np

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
