"""PPO: GAE and the clipped objective against hand computations on tiny problems."""

import numpy as np
import pytest
import torch
from tiny import LinearActor

from sparsepolicy.agents import PPO, PPOConfig, Rollout, generalized_advantages


def test_gae_by_hand_with_termination_and_truncation():
    # one env, 4 steps: episode A = steps 0-1 (truncated at 1), episode B = steps 2-3
    # (terminated at 3)
    r = np.array([[1.0], [2.0], [3.0], [4.0]])
    v = np.array([[0.5], [0.6], [0.7], [0.8]])
    v_next = np.array([[0.6], [0.9], [0.8], [5.0]])
    terminated = np.array([[False], [False], [False], [True]])
    ended = np.array([[False], [True], [False], [True]])
    g, lam = 0.9, 0.8
    adv = generalized_advantages(r, v, v_next, terminated, ended, g, lam)
    d = [1 + g * 0.6 - 0.5, 2 + g * 0.9 - 0.6, 3 + g * 0.8 - 0.7, 4 - 0.8]
    expected = [d[0] + g * lam * d[1], d[1], d[2] + g * lam * d[3], d[3]]
    np.testing.assert_allclose(adv[:, 0], expected)
    # lambda = 1, one episode: the bootstrapped discounted return minus the baseline
    v_next = np.array([[0.6], [0.7], [0.8], [5.0]])  # V(s_{t+1}) = v[t + 1] inside the episode
    none = np.zeros_like(ended)
    adv1 = generalized_advantages(r, v, v_next, none, none, g, 1.0)
    ret = sum(g**k * r[k, 0] for k in range(4)) + g**4 * v_next[3, 0]
    assert adv1[0, 0] == pytest.approx(ret - v[0, 0])


def make_ppo(**kw):
    torch.manual_seed(0)
    return PPO(LinearActor(3, 2), 3, 2, PPOConfig(value_hidden=(4,), **kw), seed=0)


def test_clipped_objective_by_hand():
    agent = make_ppo(value_coef=0.0, max_grad_norm=0.0)
    g = torch.Generator().manual_seed(1)
    obs = torch.randn(32, 3, generator=g)
    action = torch.randn(32, 2, generator=g)
    with torch.no_grad():
        log_prob, _ = agent.policy.log_prob(obs, action)
    old = log_prob + torch.linspace(-0.6, 0.6, 32)  # ratios exp(-+0.6): some outside 1 +- 0.2
    adv = torch.randn(32, generator=g)
    batch = {
        "obs": obs,
        "value_obs": obs,
        "action": action,
        "log_prob": old,
        "advantage": adv,
        "return": adv,
    }
    metrics = agent.update(batch)
    ratio = (log_prob - old).exp()
    a = (adv - adv.mean()) / (adv.std() + 1e-8)
    expected = -torch.minimum(ratio * a, ratio.clamp(0.8, 1.2) * a).mean()
    assert metrics["actor_loss"] == pytest.approx(expected.item(), rel=1e-5)
    assert metrics["clip_fraction"] == pytest.approx(
        ((ratio - 1).abs() > 0.2).float().mean().item()
    )


def test_regularizer_enters_the_policy_loss_at_the_seam():
    plain, penalised = make_ppo(), make_ppo()
    penalised.actor.penalty = 3.0
    g = torch.Generator().manual_seed(2)
    obs, action = torch.randn(16, 3, generator=g), torch.randn(16, 2, generator=g)
    with torch.no_grad():
        log_prob, _ = plain.policy.log_prob(obs, action)
    batch = {
        "obs": obs,
        "value_obs": obs,
        "action": action,
        "log_prob": log_prob,
        "advantage": torch.randn(16, generator=g),
        "return": torch.zeros(16),
    }
    reg = float(penalised.actor.regularization_loss().detach())
    assert penalised.update(batch)["actor_loss"] == pytest.approx(
        plain.update(batch)["actor_loss"] + reg, rel=1e-5
    )


def test_learn_on_a_rollout_masks_finished_envs_and_is_deterministic():
    rng = np.random.default_rng(0)
    t, n = 6, 3
    valid = np.ones((t, n), bool)
    valid[4:, 1] = False  # env 1 ended at step 3
    ended = np.zeros((t, n), bool)
    ended[3, 1] = ended[-1] = True
    rollout = Rollout(
        obs=rng.normal(size=(t, n, 3)).astype(np.float32),
        action=rng.normal(size=(t, n, 2)).astype(np.float32),
        log_prob=rng.normal(size=(t, n)).astype(np.float32),
        reward=rng.normal(size=(t, n)),
        next_obs=rng.normal(size=(t, n, 3)).astype(np.float32),
        terminated=ended & False,
        ended=ended,
        valid=valid,
    )
    a, b = make_ppo(epochs=2, minibatch_size=4), make_ppo(epochs=2, minibatch_size=4)
    assert a.learn(rollout) == b.learn(rollout)
    assert a.updates == 2 * -(-(t * n - 2) // 4)  # 16 valid transitions, 4 per minibatch
    action, log_prob = a.explore(rollout.obs[0], np.random.default_rng(3))
    assert action.shape == (3, 2) and log_prob.shape == (3,)
    np.testing.assert_array_equal(a.act(rollout.obs[0]), a.act(rollout.obs[0]))
    with pytest.raises(ValueError, match=r"ppo\.clip_range"):
        PPOConfig(clip_range=0.0)
