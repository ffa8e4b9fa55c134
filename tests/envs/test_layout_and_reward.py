"""Actuator and sensor layout, observation, costs and reward by hand (SPEC sections 1-3)."""

import gymnasium as gym
import numpy as np
import pytest

import sparsepolicy  # noqa: F401
from sparsepolicy.envs import ConvectionDiffusionReaction, KuramotoSivashinsky


def test_ks_layout():
    pde = KuramotoSivashinsky()
    np.testing.assert_array_equal(pde.sensor_indices, [4, 12, 20, 28, 36, 44, 52, 60])
    psi = pde.actuators
    assert psi.shape == (8, 64)
    np.testing.assert_array_equal(np.argmax(psi, axis=1), pde.sensor_indices)
    np.testing.assert_allclose(psi.max(axis=1), 1.0)  # peak 1, not normalised
    # one grid spacing away: exp(-1/2 (1/0.8)^2); periodic distance wraps (actuator 0 at j = 63)
    assert psi[0, 5] == pytest.approx(np.exp(-0.5 / 0.64))
    assert psi[0, 63] == pytest.approx(np.exp(-0.5 * (5 / 0.8) ** 2))
    assert 0.8 * pde.grid.dx == pytest.approx(0.275)


def test_cdr_layout():
    pde = ConvectionDiffusionReaction()
    np.testing.assert_array_equal(
        np.argmax(pde.actuators, axis=1), [12, 37, 62, 87, 112, 137, 162, 187]
    )
    np.testing.assert_array_equal(pde.sensor_indices, [0, 25, 50, 75, 100, 125, 150, 175])
    assert pde.actuators[0, 12 + 2] == pytest.approx(np.exp(-0.5 * (2 / 2.5) ** 2))
    assert pde.action_scale == 0.25


@pytest.mark.parametrize(
    "env_id, mu, scaled",
    [
        ("sparsepolicy/KuramotoSivashinsky-v0", 0.15, [1.5]),
        ("sparsepolicy/ConvectionDiffusionReaction-v0", [0.006, 0.191, 0.179], [0.6, 1.91, 1.79]),
    ],
)
def test_observation_costs_and_reward_by_hand(env_id, mu, scaled):
    env = gym.make(env_id, mu=mu)
    obs, info = env.reset(seed=3)
    pde = env.unwrapped.pde
    assert obs.dtype == np.float32 and obs.shape == (pde.n_sensors + len(scaled),)
    np.testing.assert_allclose(obs[:8], info["state"][pde.sensor_indices], rtol=1e-6)
    np.testing.assert_allclose(obs[8:], scaled, rtol=1e-6)
    np.testing.assert_allclose(info["mu"], np.atleast_1d(mu))
    assert info["t"] == pytest.approx(pde.timeline.control_start)
    rng = np.random.default_rng(0)
    for _ in range(3):
        state_before = info["state"]
        action = rng.uniform(-1, 1, 8).astype(np.float32)
        obs, reward, _, _, info = env.step(action)
        c1 = np.mean(state_before**2)  # state at the START of the step, all grid points
        c2 = np.mean((pde.action_scale * action.astype(np.float64)) ** 2)
        assert info["state_cost"] == pytest.approx(c1, rel=1e-12)
        assert info["action_cost"] == pytest.approx(c2, rel=1e-12)
        assert reward == pytest.approx(-(c1 + 0.1 * c2), rel=1e-12)
        np.testing.assert_allclose(obs[:8], info["state"][pde.sensor_indices], rtol=1e-6)


def test_info_state_is_a_copy():
    """Writing into a returned ``info["state"]`` leaves the env's state alone (the next steps
    equal those of an untouched twin), and stepping leaves an earlier ``info["state"]`` alone."""
    env, twin = (gym.make("sparsepolicy/KuramotoSivashinsky-v0", mu=0.1) for _ in range(2))
    (_, info), (_, twin_info) = env.reset(seed=0), twin.reset(seed=0)
    held, kept = twin_info["state"], twin_info["state"].copy()
    action = np.full(8, 0.5, np.float32)
    for _ in range(3):
        info["state"] *= -3.0
        *env_step, info = env.step(action)
        *twin_step, twin_info = twin.step(action)
        np.testing.assert_array_equal(info["state"], twin_info["state"])
        assert info["state_cost"] == twin_info["state_cost"]
        np.testing.assert_array_equal(env_step[0], twin_step[0])  # the observation
        assert env_step[1:] == twin_step[1:]  # reward, terminated, truncated
        np.testing.assert_array_equal(held, kept)


def test_collocated_layout_puts_sensors_and_actuator_peaks_at_segment_middles():
    from sparsepolicy.envs import PeriodicGrid, collocated_layout

    sensors, shapes = collocated_layout(PeriodicGrid(64, 22.0), 8, 0.8)
    assert sensors.tolist() == [4 + 8 * i for i in range(8)]  # the paper's KS layout
    assert np.argmax(shapes, axis=1).tolist() == sensors.tolist()
    with pytest.raises(ValueError, match="multiple of 2 \\* n_actuators=16"):
        collocated_layout(PeriodicGrid(60, 1.0), 8, 1.0)
