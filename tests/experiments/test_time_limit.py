"""How the learner treats the time limit: what it stores, what its critics see, and why the
finite horizon keeps critic targets bounded where the bootstrap does not."""

import numpy as np
import pytest
import torch
from tests.agents.tiny import LinearActor

from sparsepolicy.agents import TD3, ReplayBuffer, Rollout, TD3Config
from sparsepolicy.experiments import preset
from sparsepolicy.experiments.config import TrainConfig
from sparsepolicy.experiments.train import _Run

T = 50  # the CDR episode


def one_round(tmp_path, time_limit, agent="l0-poly-td3"):
    config = preset("smoke", "cdr", agent=agent, time_limit=time_limit)
    run = _Run(config)
    return run, run.collect()


@pytest.mark.parametrize(
    ("time_limit", "terminal_per_episode"), [("bootstrap", 0), ("terminal", 1), ("time-to-go", 1)]
)
def test_the_buffer_marks_the_time_limit_as_the_config_says(
    tmp_path, time_limit, terminal_per_episode
):
    run, row = one_round(tmp_path, time_limit)
    n = len(run.collection.buffer)
    assert n == 8 * T and row["env_steps"] == n
    terminal = run.collection.buffer.terminated[:n].reshape(T, 8)  # lockstep: step-major
    assert terminal[:-1].sum() == 0  # CDR never blows up at smoke scale
    assert terminal[-1].sum() == 8 * terminal_per_episode


def test_time_to_go_is_a_critic_input_that_the_actor_never_sees(tmp_path):
    run, _ = one_round(tmp_path, "time-to-go")
    n = len(run.collection.buffer)
    obs, next_obs = run.collection.buffer.obs[:n], run.collection.buffer.next_obs[:n]
    assert obs.shape[1] == run.env.control.obs_dim + 1
    k = np.repeat(np.arange(T), 8)
    np.testing.assert_allclose(obs[:, -1], (T - k) / T, rtol=1e-6)
    np.testing.assert_allclose(next_obs[:, -1], (T - k - 1) / T, rtol=1e-6, atol=1e-7)
    np.testing.assert_array_equal(obs[8:, :-1], next_obs[:-8, :-1])  # the same env states
    agent = run.agent
    assert agent.critic.weights[0].shape[1] == agent.obs_dim + 1 + agent.act_dim
    batch = run.collection.buffer.sample(16, np.random.default_rng(0))
    assert agent.view(batch.obs).shape[1] == agent.obs_dim  # the actor: env observation only
    plain = obs[:16, :-1]
    np.testing.assert_array_equal(agent.act(obs[:16]), agent.act(plain))


def test_ppo_stops_the_bootstrap_at_the_time_limit_under_a_finite_horizon(tmp_path, monkeypatch):
    seen = {}
    for time_limit in ("bootstrap", "time-to-go"):
        config = preset("smoke", "cdr", agent="l0-poly-ppo", time_limit=time_limit)
        run = _Run(config)
        learn = run.agent.learn

        def spy(rollout: Rollout, learn=learn, key=time_limit):
            seen[key] = rollout
            return learn(rollout)

        monkeypatch.setattr(run.agent, "learn", spy)
        run.collect()
    assert seen["bootstrap"].terminated.sum() == 0
    assert seen["time-to-go"].terminated[-1].all() and seen["time-to-go"].ended[-1].all()
    assert seen["time-to-go"].obs.shape[-1] == seen["bootstrap"].obs.shape[-1] + 1
    assert run.agent.value[0].in_features == run.agent.obs_dim + 1


def test_auto_resolves_per_pde_and_bad_values_are_refused():
    for env, chosen in (("ks", "bootstrap"), ("cdr", "time-to-go")):
        assert TrainConfig(env=env).learner_time_limit == chosen
    assert TrainConfig(env="cdr", time_limit="bootstrap").learner_time_limit == "bootstrap"
    with pytest.raises(ValueError, match="time_limit must be"):
        TrainConfig(time_limit="infinite")


def _toy_targets(time_limit: str, updates: int = 2000) -> np.ndarray:
    """TD targets of TD3 with gamma = 1 on an episodic toy problem with rewards in [-1, 0].

    Episodes of ``T = 10`` steps on a 1-d state; the finite-horizon value of any policy lies in
    ``[-10, 0]``. With the bootstrap at the time limit and gamma = 1 the infinite-horizon value
    does not exist (as on CDR, where the cost grows faster than gamma discounts).
    """
    horizon, episodes = 10, 200
    rng = np.random.default_rng(0)
    buffer = ReplayBuffer(2, 1, horizon * episodes)
    for _ in range(episodes):
        x = rng.uniform(-1, 1)
        for k in range(horizon):
            a = rng.uniform(-1, 1)
            x_next = float(np.clip(0.9 * x + 0.3 * a, -1, 1))
            reward = -min(1.0, x * x + 0.1 * a * a)
            left, left_next = (horizon - k) / horizon, (horizon - k - 1) / horizon
            end = k == horizon - 1 and time_limit != "bootstrap"
            buffer.add([[x, left]], [[a]], [reward], [[x_next, left_next]], [float(end)])
            x = x_next
    torch.manual_seed(0)
    config = TD3Config(gamma=1.0, tau=0.05, critic_hidden=(32, 32), batch_size=64, critic_lr=1e-3)
    agent = TD3(LinearActor(1, 1), 1, 1, config, seed=0, time_feature=True)
    targets = []
    for _ in range(updates):
        batch = buffer.sample(64, rng)
        targets.append(agent.target_values(batch).abs().max().item())
        agent.update(batch)
    return np.array(targets)


def test_finite_horizon_targets_stay_bounded_where_the_bootstrap_grows():
    bound = 10 * 1.0  # |value| <= T max|r| for every policy of the episodic problem
    finite = _toy_targets("time-to-go")
    assert finite.max() <= 1.25 * bound  # up to the critic's fitting error
    # with the bootstrap the targets have no fixed point: they grow past any episodic value
    bootstrap = _toy_targets("bootstrap")
    assert bootstrap[-100:].max() > 1.25 * bound
    assert bootstrap[-100:].mean() > 2 * bootstrap[200:300].mean()
