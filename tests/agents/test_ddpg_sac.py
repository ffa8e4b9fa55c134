"""DDPG and SAC updates against hand computations on tiny networks; the Gaussian policy."""

import math

import numpy as np
import pytest
import torch
from tiny import LinearActor, batch

from sparsepolicy.agents import DDPG, SAC, DDPGConfig, SACConfig, StackedQ
from sparsepolicy.policies import PolynomialLibrary, SparsePolynomialActor
from sparsepolicy.policies.stochastic import GaussianPolicy


def _ddpg(**config):
    torch.manual_seed(0)
    return DDPG(LinearActor(3, 2), 3, 2, DDPGConfig(critic_hidden=(4,), **config), seed=1)


def test_ddpg_has_one_critic_not_td3s_twin():
    agent = _ddpg()
    assert agent.critic.n_critics == agent.critic_target.n_critics == 1
    assert agent.critic(torch.zeros(5, 3), torch.zeros(5, 2)).shape == (1, 5)


def test_ddpg_targets_have_no_smoothing_noise():
    """The target is ``r + gamma (1 - d) Q'(s', pi'(s'))`` exactly, call after call (smoothing
    noise would be drawn afresh from the agent's generator on every call)."""
    agent = _ddpg()
    b = batch(n=6, terminated=[0, 1, 0, 0, 0, 1])
    with torch.no_grad():
        next_q = agent.critic_target(b.next_obs, agent.actor_target(b.next_obs)).min(0).values
    expected = b.reward + 0.99 * (1 - b.terminated) * next_q
    for _ in range(3):
        torch.testing.assert_close(agent.target_values(b), expected, rtol=0, atol=0)


def test_ddpg_updates_the_actor_and_the_targets_on_every_step():
    agent = _ddpg()
    b = batch(n=6)
    for _ in range(3):  # TD3's policy_delay=2 would skip the actor on the first and third
        actor, target = agent.actor.linear.weight.clone(), agent.actor_target.linear.weight.clone()
        assert "actor_loss" in agent.update(b)
        assert not torch.equal(agent.actor.linear.weight, actor)
        assert not torch.equal(agent.actor_target.linear.weight, target)


def test_ddpg_hyperparameters_are_the_papers():
    cfg = DDPGConfig()
    assert (cfg.actor_lr, cfg.critic_lr, cfg.tau, cfg.batch_size) == (1e-4, 1e-3, 1e-3, 64)
    assert cfg.critic_hidden == (400, 300) and cfg.critic_weight_decay == 1e-2
    agent = _ddpg()
    assert agent.critic_optimizer.param_groups[0]["weight_decay"] == 1e-2
    assert agent.actor_optimizer.param_groups[0]["weight_decay"] == 0
    with pytest.raises(ValueError, match=r"ddpg\.tau"):
        DDPGConfig(tau=0.0)


def test_squashed_gaussian_log_prob_matches_change_of_variables():
    torch.manual_seed(0)
    policy = GaussianPolicy(LinearActor(3, 2), squash=True, init_log_std=-0.3).double()
    obs = torch.randn(200, 3, dtype=torch.float64)
    g = torch.Generator().manual_seed(3)
    action, log_prob = policy.sample(obs, g)
    mean, std = policy.mean(obs), policy.std()
    u = torch.atanh(action)
    base = torch.distributions.Normal(mean, std).log_prob(u).sum(-1)
    expected = base - torch.log1p(-action.square()).sum(-1)
    torch.testing.assert_close(log_prob, expected, rtol=1e-6, atol=1e-6)
    # the deterministic action is the actor's: tanh of the mean
    torch.testing.assert_close(policy(obs), torch.tanh(mean))


def test_unsquashed_gaussian_log_prob_and_entropy():
    torch.manual_seed(0)
    policy = GaussianPolicy(LinearActor(3, 2), squash=False, init_log_std=0.2).double()
    obs = torch.randn(50, 3, dtype=torch.float64)
    action = torch.randn(50, 2, dtype=torch.float64)
    log_prob, entropy = policy.log_prob(obs, action)
    dist = torch.distributions.Normal(policy.actor(obs), policy.std())
    torch.testing.assert_close(log_prob, dist.log_prob(action).sum(-1))
    torch.testing.assert_close(entropy, dist.entropy().sum(-1))
    with pytest.raises(ValueError, match="squash=False"):
        GaussianPolicy(LinearActor(3, 2), squash=True).log_prob(obs.float(), action.float())
    with pytest.raises(ValueError, match="init_log_std"):
        GaussianPolicy(LinearActor(3, 2), squash=True, init_log_std=9.0)


def make_sac(**overrides):
    torch.manual_seed(0)
    cfg = SACConfig(critic_hidden=(4,), **overrides)
    return SAC(LinearActor(3, 2), 3, 2, cfg, seed=1)


def test_sac_soft_target_by_hand():
    agent = make_sac(initial_alpha=0.5)
    b = batch(n=6, terminated=[0, 0, 1, 0, 0, 0])
    state = agent.generator.get_state()
    target = agent.target_values(b)
    agent.generator.set_state(state)
    with torch.no_grad():
        next_action, next_log_prob = agent.policy.sample(b.next_obs, agent.generator)
        q = agent.critic_target(b.next_obs, next_action).min(dim=0).values
    expected = b.reward + 0.99 * (1 - b.terminated) * (q - 0.5 * next_log_prob)
    torch.testing.assert_close(target, expected)
    torch.testing.assert_close(target[2], b.reward[2])  # a termination does not bootstrap


def test_sac_temperature_update_by_hand():
    agent = make_sac(alpha_lr=0.1)
    assert agent.target_entropy == -2.0
    b = batch(n=6, seed=4)
    log_alpha0 = agent.log_alpha.item()
    metrics = agent.update(b)
    # d/dlog_alpha of -(log_alpha (log_prob + target_entropy)).mean() = -(mean log_prob - 2)
    # = entropy + 2; Adam's first step moves log_alpha by lr against the gradient's sign.
    grad = metrics["entropy"] + agent.target_entropy
    assert agent.log_alpha.item() == pytest.approx(log_alpha0 + 0.1 * math.copysign(1, grad))


def test_sac_regularizer_at_the_seam_and_state_round_trip():
    plain, penalised = make_sac(), make_sac()
    penalised.actor.penalty = 10.0
    b = batch(n=6, seed=5)
    m_plain, m_pen = plain.update(b), penalised.update(b)
    assert m_pen["regularization"] > 0
    assert m_pen["actor_loss"] == pytest.approx(m_plain["actor_loss"] + m_pen["regularization"])
    other = make_sac()
    other.actor.penalty = 10.0  # a constructor argument, not state
    other.load_state_dict(penalised.state_dict())
    for x, y in zip(other.policy.parameters(), penalised.policy.parameters(), strict=True):
        assert torch.equal(x, y)
    assert other.alpha == penalised.alpha and other.updates == 1
    b2 = batch(n=6, seed=6)
    assert other.update(b2) == penalised.update(b2)  # same generator state: same update


def test_sac_acts_deterministically_or_explores():
    agent = make_sac()
    obs = np.random.default_rng(0).normal(size=(16, 3)).astype(np.float32)
    np.testing.assert_array_equal(agent.act(obs), agent.act(obs))
    with torch.no_grad():
        np.testing.assert_allclose(agent.act(obs), agent.actor(torch.from_numpy(obs)).numpy())
    explored = agent.act(obs, np.random.default_rng(1))
    assert explored.dtype == np.float32 and np.abs(explored).max() <= 1
    assert not np.allclose(explored, agent.act(obs))


def test_sparse_actor_is_a_sac_mean_with_gates():
    torch.manual_seed(0)
    actor = SparsePolynomialActor(3, 2, PolynomialLibrary(3, 2), init_bound=0.1)
    agent = SAC(actor, 3, 2, SACConfig(critic_hidden=(4,)), seed=0)
    before = float(actor.regularization_loss().detach())
    metrics = agent.update(batch(n=6, seed=7))
    assert metrics["regularization"] == pytest.approx(before)
    assert actor.dictionary.gate.log_alpha.grad is not None
    assert isinstance(agent.critic, StackedQ) and agent.critic.n_critics == 2
