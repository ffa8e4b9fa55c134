"""The evaluation protocol in one batched env: every row is the episode its entry alone gives."""

import numpy as np

from sparsepolicy.experiments import preset, run_policy
from sparsepolicy.experiments.evaluate import evaluate_policy, evaluation_plan


def test_the_batched_evaluation_is_each_entrys_own_run_bit_for_bit():
    config = preset("smoke", "ks", max_episode_steps=30)
    plan = evaluation_plan(config.pde_entry.pde.parameters, config)
    assert {noise for _, _, noise in plan} == {0.0, config.eval_noise} and len(plan) > 2
    weights = np.random.default_rng(0).normal(0.0, 0.3, (9, 8))

    def policy(obs):  # a nonlinear law of the sensors and mu
        return np.tanh(obs @ weights).astype(np.float32)

    rows = evaluate_policy(config.pde_entry.env_id, policy, plan, 30)
    expected = []
    for set_name, mu, noise in plan:
        alone = run_policy(config.pde_entry.env_id, policy, mu, noise, 30)
        expected += [
            (set_name, noise, i, alone["return"][i], alone["c1"][i]) for i in range(len(mu))
        ]
    got = [(r["set"], r["noise"], r["index"], r["return"], r["c1"]) for r in rows]
    assert got == expected
    # the noisy entries differ from the clean ones of the same set (the noise is applied)
    clean, noisy = (
        [r["return"] for r in rows if r["set"] == "interpolation" and r["noise"] == n]
        for n in (0.0, config.eval_noise)
    )
    assert clean != noisy
