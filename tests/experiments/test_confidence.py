"""The interval estimates and verdicts against their definitions (Agarwal et al. 2021)."""

import numpy as np
import pytest
import scipy.stats

from sparsepolicy.experiments.confidence import (
    aggregate_iqm,
    aggregate_mean,
    improvement_interval,
    interval,
    performance_profile,
    probability_of_improvement,
    score_matrices,
    verdict,
    verdicts,
)


@pytest.mark.parametrize("shape", [(4, 6), (5, 3), (8, 24), (1, 7)])
def test_iqm_is_the_25_percent_trimmed_mean_of_all_scores(shape):
    scores = np.random.default_rng(1).lognormal(size=shape)
    expected = scipy.stats.trim_mean(scores, proportiontocut=0.25, axis=None)
    assert aggregate_iqm(scores) == pytest.approx(expected, rel=1e-12)
    assert aggregate_mean(scores) == pytest.approx(scores.mean(), rel=1e-12)
    # one failed seed moves the mean, hardly the IQM
    failed = scores.copy()
    failed[0] = 100.0
    if shape[0] >= 4:
        assert abs(aggregate_iqm(failed) - aggregate_iqm(scores)) < 0.1 * (
            aggregate_mean(failed) - aggregate_mean(scores)
        )


def test_probability_of_improvement_is_the_mann_whitney_statistic_averaged_over_tasks():
    rng = np.random.default_rng(2)
    x = rng.integers(0, 5, size=(6, 4)).astype(float)  # integers: ties on purpose
    y = rng.integers(1, 6, size=(5, 4)).astype(float)
    # lower is better: P(X < Y) + P(X = Y) / 2 is U of "y greater than x" over the pairs
    expected = np.mean(
        [scipy.stats.mannwhitneyu(y[:, t], x[:, t]).statistic / (6 * 5) for t in range(4)]
    )
    assert probability_of_improvement(x, y) == pytest.approx(expected, rel=1e-12)
    assert probability_of_improvement(x, y) + probability_of_improvement(y, x) == pytest.approx(1)
    assert probability_of_improvement(x, x) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="same tasks"):
        probability_of_improvement(x, y[:, :3])


def test_the_bootstrap_resamples_runs_and_never_mixes_tasks():
    # every run scores the same on a task: resampling runs changes nothing, while a bootstrap
    # that mixed tasks would move the mean
    scores = np.tile(np.arange(6.0), (5, 1))
    assert interval(scores) == pytest.approx((2.5, 2.5))
    assert interval(scores, aggregate_iqm) == pytest.approx((aggregate_iqm(scores),) * 2)
    # one run: nothing to resample
    single = np.random.default_rng(3).normal(size=(1, 8))
    assert interval(single) == pytest.approx((single.mean(), single.mean()))


def test_the_mean_interval_covers_the_true_mean_about_95_percent_of_the_time():
    rng = np.random.default_rng(4)
    trials, covered = 300, 0
    for trial in range(trials):
        # per-run offsets (the seed effect) plus per-entry noise, true mean 1
        scores = 1 + rng.normal(size=(12, 1)) * 0.3 + rng.normal(size=(12, 6)) * 0.2
        low, high = interval(scores, reps=400, seed=trial)
        covered += low <= 1 <= high
    # the percentile bootstrap is a little narrow with 12 runs: 0.90 here. Resampling each
    # task's runs apart (rliable's stratified bootstrap) covers 0.57: a run's entries share
    # its offset, which that bootstrap averages away
    assert 0.86 <= covered / trials <= 0.99


def test_improvement_intervals_and_the_verdict_rule():
    rng = np.random.default_rng(5)
    good = rng.normal(0.05, 0.01, size=(8, 12))
    bad = rng.normal(0.5, 0.1, size=(8, 12))
    same = good[::-1]  # the same runs in another order
    p, low, high = improvement_interval(good, bad)
    assert p == 1.0 and low == 1.0 and verdict(low, high) == "yes"
    assert verdict(*improvement_interval(bad, good)[1:]) == "no"
    p, low, high = improvement_interval(good, same)
    assert low < p < high and verdict(low, high) == "undecided"
    assert improvement_interval(good, same) == improvement_interval(good, same)  # seeded
    assert verdict(0.51, 0.9) == "yes" and verdict(0.1, 0.49) == "no"
    assert verdict(0.5, 0.9) == "undecided" and verdict(0.2, 0.5) == "undecided"


def test_performance_profile_counts_the_scores_at_or_below_each_threshold():
    scores = np.array([[0.1, 0.2, 0.4], [0.3, 0.2, 0.8]])
    fraction, low, high = performance_profile(scores, np.array([0.05, 0.2, 0.35, 1.0]))
    np.testing.assert_allclose(fraction, [0, 3 / 6, 4 / 6, 1])
    assert np.all(low <= fraction + 1e-12) and np.all(fraction <= high + 1e-12)
    assert low[0] == high[0] == 0 and low[-1] == high[-1] == 1


def _rows(agent, seed, values, set_name="extrapolation", noise=0.0):
    return [
        {
            "env": "ks",
            "agent": agent,
            "policy": "selected",
            "seed": seed,
            "set": set_name,
            "noise": noise,
            "index": i,
            "c1": v,
        }
        for i, v in enumerate(values)
    ]


def test_score_matrices_put_a_seed_per_row_and_an_entry_per_column():
    rows = _rows("td3", 7, [3.0, 4.0]) + _rows("td3", 1, [1.0, 2.0])
    seeds, matrix = score_matrices(rows[::-1])[("ks", "td3", "selected", "extrapolation", 0.0)]
    assert seeds == [1, 7]
    np.testing.assert_array_equal(matrix, [[1, 2], [3, 4]])
    with pytest.raises(ValueError, match="seed 7 was evaluated on entries \\[0\\]"):
        score_matrices(_rows("td3", 1, [1.0, 2.0]) + _rows("td3", 7, [3.0]))


def test_verdicts_judge_each_claim_where_both_agents_ran():
    rng = np.random.default_rng(6)
    rows = []
    for seed in range(8):
        rows += _rows("l0-poly-td3", seed, rng.normal(0.4, 0.02, 6))
        rows += _rows("td3", seed, rng.normal(0.6, 0.02, 6))
        rows += _rows("l1-poly-td3", seed, rng.normal(0.4, 0.02, 6))
    table = verdicts(rows)
    by_claim = {(r["x"], r["y"]): r for r in table}
    assert set(by_claim) == {
        ("l0-poly-td3", "td3"),
        ("l0-poly-td3", "l1-poly-td3"),
        ("l1-poly-td3", "td3"),
    }
    assert by_claim[("l0-poly-td3", "td3")]["verdict"] == "yes"
    assert by_claim[("l0-poly-td3", "l1-poly-td3")]["verdict"] == "undecided"
    assert by_claim[("l0-poly-td3", "td3")]["runs_x"] == 8


def test_a_study_of_shared_laws_judges_them_against_the_dnns_and_feedback():
    """On 64 jets no law per actuator is built: the study's claims are the shared law's."""
    rng = np.random.default_rng(7)
    rows = []
    for seed in range(4):
        rows += _rows("l0-local-td3", seed, rng.normal(0.2, 0.01, 6))
        rows += _rows("td3", seed, rng.normal(2.0, 0.3, 6))
        rows += _rows("td3-tuned", seed, rng.normal(6.0, 0.3, 6))
        rows += _rows("td3-tuned-local", seed, rng.normal(0.3, 0.02, 6))
        rows += _rows("l0-local-apg", seed, rng.normal(0.2, 0.01, 6))  # --preset fast's
    claims = {(r["x"], r["y"]): r["verdict"] for r in verdicts(rows)}
    assert claims == {
        ("l0-local-td3", "td3"): "yes",
        ("l0-local-td3", "td3-tuned"): "yes",
        ("l0-local-td3", "td3-tuned-local"): "yes",
        ("l0-local-apg", "l0-local-td3"): "undecided",  # the same c1: neither is better
    }


def test_verdicts_refuse_agents_evaluated_on_sets_of_other_sizes_with_a_message():
    # a smoke study (2 entries per set) and a fast one (4) in one directory: a numpy
    # broadcasting error before this message existed
    rows = []
    for seed in (1, 7):
        rows += _rows("l0-poly-td3", seed, [0.1, 0.2])
        rows += _rows("td3", seed, [0.3, 0.4, 0.5, 0.6])
    with pytest.raises(ValueError, match=r"other sizes \(2 and 4 entries\).*own directory"):
        verdicts(rows)
