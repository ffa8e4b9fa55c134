"""Seeded determinism, noise-stream independence, single == vector, autoreset semantics."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import sparsepolicy  # noqa: F401
from sparsepolicy.envs import TRANSIENT_CACHE, ParametricPDEVectorEnv, make_vec

IDS = ["sparsepolicy/KuramotoSivashinsky-v0", "sparsepolicy/ConvectionDiffusionReaction-v0"]


def rollout_single(env_id, seed, n_steps, **kwargs):
    env = gym.make(env_id, **kwargs)
    obs, info = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out = [obs]
    rewards = []
    for _ in range(n_steps):
        obs, r, *_ = env.step(rng.uniform(-1, 1, 8).astype(np.float32))
        out.append(obs)
        rewards.append(r)
    return np.array(out), np.array(rewards), info["mu"]


@pytest.mark.parametrize("env_id", IDS)
def test_same_seed_same_trajectory(env_id):
    a = rollout_single(env_id, 5, 20, sensor_noise=0.25)
    b = rollout_single(env_id, 5, 20, sensor_noise=0.25)
    c = rollout_single(env_id, 6, 20, sensor_noise=0.25)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert not np.array_equal(a[0], c[0])


@pytest.mark.parametrize("env_id", IDS)
def test_vector_env_rows_equal_single_envs_bitwise(env_id):
    n, seed, steps = 4, 11, 15
    vec = make_vec(env_id, n, sensor_noise=0.25)
    obs, info = vec.reset(seed=seed)
    rngs = [np.random.default_rng(seed + i) for i in range(n)]
    vec_obs, vec_rewards = [obs], []
    for _ in range(steps):
        actions = np.stack([r.uniform(-1, 1, 8) for r in rngs]).astype(np.float32)
        obs, reward, *_ = vec.step(actions)
        vec_obs.append(obs)
        vec_rewards.append(reward)
    vec_obs, vec_rewards = np.array(vec_obs), np.array(vec_rewards)
    for i in range(n):
        single_obs, single_rewards, _ = rollout_single(env_id, seed + i, steps, sensor_noise=0.25)
        np.testing.assert_array_equal(vec_obs[:, i], single_obs)
        np.testing.assert_array_equal(vec_rewards[:, i], single_rewards)


def test_per_row_sensor_noise_rows_equal_the_single_envs_of_their_noise():
    # One env of clean and noisy rows (a batched evaluation) gives each row the episode of a
    # single env with that row's noise, bit for bit; a clean row draws no noise.
    n, seed, steps, stds = 3, 2, 10, np.array([0.0, 0.25, 0.5])
    vec = make_vec(IDS[0], n, sensor_noise=stds)
    obs, _ = vec.reset(seed=seed)
    rngs = [np.random.default_rng(seed + i) for i in range(n)]
    vec_obs = [obs]
    for _ in range(steps):
        obs, *_ = vec.step(np.stack([r.uniform(-1, 1, 8) for r in rngs]).astype(np.float32))
        vec_obs.append(obs)
    vec_obs = np.array(vec_obs)
    for i in range(n):
        single_obs, _, _ = rollout_single(IDS[0], seed + i, steps, sensor_noise=stds[i])
        np.testing.assert_array_equal(vec_obs[:, i], single_obs)
    with pytest.raises(ValueError, match=r"sensor_noise must be one std or one per env \(3,\)"):
        make_vec(IDS[0], 3, sensor_noise=[0.1, 0.2])
    with pytest.raises(ValueError, match="sensor_noise must be a finite std >= 0"):
        make_vec(IDS[0], 2, sensor_noise=[0.1, -0.2])


def test_vector_determinism_and_independent_noise_streams():
    def run(seed):
        vec = make_vec(IDS[0], 8, mu=0.05, sensor_noise=0.25)
        obs, _ = vec.reset(seed=seed)
        return obs, vec

    obs_a, vec = run(3)
    obs_b, _ = run(3)
    np.testing.assert_array_equal(obs_a, obs_b)
    # same mu and (deterministic) initial condition: the rows differ only by their noise
    noise = obs_a[:, :8] - vec.unwrapped.control.y[:, vec.pde.sensor_indices].numpy()
    assert np.std(noise) == pytest.approx(0.25, rel=0.3)
    corr = np.corrcoef(noise)
    off_diagonal = corr[~np.eye(8, dtype=bool)]
    assert np.max(np.abs(off_diagonal)) < 0.95
    assert len({row.tobytes() for row in noise}) == 8


def test_next_step_autoreset_semantics():
    vec = make_vec(IDS[1], 2, mu=[0.002, 0.15, 0.15])
    assert vec.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    vec.reset(seed=0)
    zeros = np.zeros((2, 8), np.float32)
    for step in range(50):
        _, reward, terminated, truncated, info = vec.step(zeros)
    assert np.all(truncated) and not np.any(terminated)
    obs, reward, terminated, truncated, info = vec.step(np.ones((2, 8), np.float32))
    np.testing.assert_array_equal(reward, 0.0)  # the reset step ignores the action
    assert not np.any(truncated | terminated)
    assert np.all(info["t"] == 5.0)


def test_same_step_autoreset_returns_final_observation():
    vec = make_vec(IDS[1], 3, autoreset_mode="SameStep")
    vec.reset(seed=1)
    zeros = np.zeros((3, 8), np.float32)
    for _ in range(50):
        obs, reward, terminated, truncated, info = vec.step(zeros)
    assert np.all(truncated)
    assert "final_obs" in info and info["_final_obs"].all()
    assert not np.array_equal(info["final_obs"], obs)
    np.testing.assert_allclose(info["t"], 5.0)  # the returned obs starts the new episode
    np.testing.assert_allclose(info["final_info"]["t"], 15.0)


def test_reset_options_per_env_mu_and_mask():
    vec = make_vec(IDS[0], 3)
    obs, info = vec.reset(seed=0, options={"mu": [[0.1], [-0.1], [0.2]]})
    np.testing.assert_allclose(info["mu"][:, 0], [0.1, -0.1, 0.2])
    np.testing.assert_allclose(obs[:, 8], [1.0, -1.0, 2.0], rtol=1e-6)
    vec.step(np.zeros((3, 8), np.float32))
    obs2, info2 = vec.reset(options={"mu": 0.0, "reset_mask": np.array([False, True, False])})
    assert info2["_mu"].tolist() == [False, True, False]
    np.testing.assert_allclose(obs2[:, 8], [1.0, 0.0, 2.0], atol=1e-6)


def test_gymnasium_make_vec_uses_the_batched_env():
    vec = gym.make_vec(IDS[0], num_envs=2, mu=0.1)
    assert type(vec.unwrapped) is ParametricPDEVectorEnv  # the class itself, not a namesake
    _, info = vec.reset(seed=0)
    np.testing.assert_allclose(info["mu"], [[0.1], [0.1]])  # with the kwargs given


def test_transient_cache_is_invisible_to_results():
    TRANSIENT_CACHE.clear()
    env = gym.make(IDS[0], mu=0.1)
    obs_fresh, info_fresh = env.reset(seed=0)
    assert TRANSIENT_CACHE.misses == 1
    obs_cached, info_cached = env.reset(seed=0)
    assert TRANSIENT_CACHE.hits == 1
    np.testing.assert_array_equal(info_fresh["state"], info_cached["state"])
    # computed inside a batch of other parameters, the same transient is bit-identical
    TRANSIENT_CACHE.clear()
    vec = make_vec(IDS[0], 3)
    _, info = vec.reset(seed=0, options={"mu": [[0.2], [0.1], [-0.05]]})
    np.testing.assert_array_equal(info["state"][1], info_fresh["state"])


def test_transient_cache_is_bounded():
    import torch

    from sparsepolicy.envs.cache import TransientCache

    cache = TransientCache(max_bytes=5_000)
    for i in range(100):
        cache.put(("k", bytes([i])), torch.zeros(33, dtype=torch.complex128))
    assert cache.nbytes <= 5_000 and 0 < len(cache) < 100
    assert cache.get(("k", bytes([99]))) is not None and cache.get(("k", bytes([0]))) is None


def test_short_horizon_truncates_single_and_vector():
    env = gym.make(IDS[0], max_episode_steps=5)
    env.reset(seed=0)
    truncs = [env.step(np.zeros(8, np.float32))[3] for _ in range(5)]
    assert truncs == [False] * 4 + [True]
    vec = make_vec(IDS[0], 2, max_episode_steps=3)
    vec.reset(seed=0)
    truncs = [vec.step(np.zeros((2, 8), np.float32))[3].all() for _ in range(3)]
    assert truncs == [False, False, True]
