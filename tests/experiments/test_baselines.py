"""The proportional-feedback baseline: which sensor each actuator reads, the gain the validation
set selects (never a test set), and the rows every report puts beside the zero action."""

import numpy as np
import pytest

from sparsepolicy.envs import pde_entry
from sparsepolicy.experiments import preset
from sparsepolicy.experiments.baselines import (
    actuator_sensors,
    feedback_policy,
    selected_feedback,
)
from sparsepolicy.experiments.evaluate import evaluate_policy, evaluation_plan
from sparsepolicy.experiments.results import baseline_rows, reference_rows


def test_each_actuator_reads_its_own_sensor_or_the_two_beside_it():
    # KS: a sensor at every actuator's centre
    np.testing.assert_array_equal(actuator_sensors(pde_entry("ks").pde), np.eye(8))
    # CDR: sensors at 25 i, actuators centred at 25 i + 12 (between sensors i and i + 1),
    # the last one between sensor 7 and, across the periodic boundary, sensor 0
    weights = actuator_sensors(pde_entry("cdr").pde)
    expected = 0.5 * (np.eye(8) + np.roll(np.eye(8), 1, axis=1))
    np.testing.assert_array_equal(weights, expected)
    # a 2-D lattice with its sensors at the jets
    assert actuator_sensors(pde_entry("ks2d").pde).sum(axis=1).tolist() == [1.0] * 16


def test_the_law_pushes_each_actuator_against_its_sensor_up_to_the_bound():
    policy = feedback_policy(np.eye(2), 10.0)
    obs = np.array([[0.01, -0.2, 7.0]], np.float32)  # two sensors, then a parameter
    np.testing.assert_allclose(policy(obs), -np.tanh([[0.1, -2.0]]), rtol=1e-6)


def test_the_gain_is_the_validation_sets_choice_and_the_rows_its_evaluation():
    config = preset("smoke", "cdr", agent="td3")
    gains = (0.3, 3.0, 30.0)
    gain, rows = selected_feedback(config, gains)
    pde = config.pde_entry.pde
    plan = evaluation_plan(pde.parameters, config)
    weights = actuator_sensors(pde)
    validation = [e for e in plan if e[0] == "validation"]
    returns = [
        np.mean([r["return"] for r in evaluate_policy(config.pde_entry.env_id, p, validation)])
        for p in (feedback_policy(weights, g) for g in gains)
    ]
    assert gain == gains[int(np.argmax(returns))]
    assert len(set(np.round(returns, 6))) == 3  # the choice is not a tie
    again = evaluate_policy(config.pde_entry.env_id, feedback_policy(weights, gain), plan)
    assert [r["c1"] for r in rows] == pytest.approx([r["c1"] for r in again])


def test_the_report_rows_are_one_selected_law_with_a_term_per_actuator_and_beat_zero():
    config = preset("smoke", "cdr", agent="td3")
    rows = baseline_rows(config)
    zero = reference_rows(config)
    assert {r["set"] for r in rows} == {"interpolation", "extrapolation"}  # no validation row
    assert {(r["agent"], r["policy"], r["seed"], r["active_terms"]) for r in rows} == {
        ("feedback", "selected", "", 8)
    }
    assert [(r["set"], r["noise"], r["index"]) for r in rows] == [
        (r["set"], r["noise"], r["index"]) for r in zero
    ]
    # the uncontrolled CDR grows (r > 0); the feedback holds it near 0
    assert np.mean([r["c1"] for r in rows]) < 0.2 * np.mean([r["c1"] for r in zero])
