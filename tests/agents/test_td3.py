"""TD3 update against hand computations on tiny networks; buffer semantics."""

import numpy as np
import pytest
import torch
from tiny import LinearActor, batch

from sparsepolicy.agents import TD3, ReplayBuffer, StackedQ, TD3Config, Transitions
from sparsepolicy.policies import InputNormalizer


def make_agent(**overrides):
    torch.manual_seed(0)
    cfg = TD3Config(critic_hidden=(4,), **overrides)
    return TD3(LinearActor(3, 2), obs_dim=3, act_dim=2, config=cfg, seed=1)


def numpy_q(critic: StackedQ, obs, action, i):
    x = np.concatenate([obs, action], axis=1)
    for j, (w, b) in enumerate(zip(critic.weights, critic.biases, strict=True)):
        x = x @ w[i].detach().numpy() + b[i, 0].detach().numpy()
        if j < len(critic.weights) - 1:
            x = np.maximum(x, 0)
    return x[:, 0]


def test_twin_q_matches_two_separate_mlps():
    critic = StackedQ(3, 2, (4, 5))
    obs, action = torch.randn(7, 3), torch.randn(7, 2)
    q = critic(obs, action).detach().numpy()
    for i in range(2):
        np.testing.assert_allclose(q[i], numpy_q(critic, obs.numpy(), action.numpy(), i), rtol=1e-5)
    np.testing.assert_allclose(critic.q1(obs, action).detach().numpy(), q[0], rtol=1e-6)


def test_targets_by_hand_without_smoothing_noise():
    agent = make_agent(target_noise=0.0)
    b = batch(terminated=[0, 1, 0, 0, 1])
    target = agent.target_values(b).numpy()
    next_a = np.tanh(b.next_obs.numpy() @ agent.actor_target.linear.weight.detach().numpy().T)
    q = np.minimum(*(numpy_q(agent.critic_target, b.next_obs.numpy(), next_a, i) for i in (0, 1)))
    expected = b.reward.numpy() + 0.99 * (1 - b.terminated.numpy()) * q
    np.testing.assert_allclose(target, expected, rtol=1e-5, atol=1e-6)
    # a terminated transition does not bootstrap; a truncated one (terminated = 0) does
    np.testing.assert_allclose(target[[1, 4]], b.reward.numpy()[[1, 4]], rtol=1e-6)


def test_target_smoothing_noise_is_clipped():
    # The agent's own targets: with huge noise every clipped perturbation is exactly +-clip
    # before the action clamp, so the target equals the critic at one of those few actions.
    clip = 0.5
    agent = make_agent(target_noise=1e6, target_noise_clip=clip)
    b = batch(n=64)
    target = agent.target_values(b).numpy()
    next_obs = b.next_obs.numpy()
    base = np.tanh(next_obs @ agent.actor_target.linear.weight.detach().numpy().T)
    # every sign pattern of +-clip on the 2 action dimensions, clamped to [-1, 1]
    candidates = []
    for signs in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
        a = np.clip(base + clip * np.array(signs), -1, 1)
        q = np.minimum(*(numpy_q(agent.critic_target, next_obs, a, i) for i in (0, 1)))
        candidates.append(b.reward.numpy() + 0.99 * q)
    candidates = np.stack(candidates)
    assert np.all(np.abs(candidates - target).min(axis=0) < 1e-4)
    # and unclipped noise would not be: the same targets without the clip differ
    unclipped = make_agent(target_noise=1e6, target_noise_clip=1e9)
    far = unclipped.target_values(b).numpy()
    assert np.abs(candidates - far).min(axis=0).max() > 1e-3


def test_policy_delay_and_polyak():
    agent = make_agent(tau=0.25)
    actor0 = agent.actor.linear.weight.detach().clone()
    target_actor0 = agent.actor_target.linear.weight.detach().clone()
    target_critic0 = [w.detach().clone() for w in agent.critic_target.weights]
    m1 = agent.update(batch(seed=1))
    assert "actor_loss" not in m1  # update 1 of policy_delay = 2: critic only
    assert torch.equal(agent.actor.linear.weight, actor0)
    assert torch.equal(agent.actor_target.linear.weight, target_actor0)
    assert all(
        torch.equal(a, b) for a, b in zip(agent.critic_target.weights, target_critic0, strict=True)
    )
    m2 = agent.update(batch(seed=2))
    assert "actor_loss" in m2
    new_actor = agent.actor.linear.weight.detach()
    assert not torch.equal(new_actor, actor0)
    expected = 0.75 * target_actor0 + 0.25 * new_actor
    torch.testing.assert_close(agent.actor_target.linear.weight, expected)
    for w_t, w0, w in zip(
        agent.critic_target.weights, target_critic0, agent.critic.weights, strict=True
    ):
        torch.testing.assert_close(w_t, 0.75 * w0 + 0.25 * w.detach())


def test_regularization_enters_the_actor_loss_at_the_seam():
    plain, penalised = make_agent(), make_agent()
    penalised.actor.penalty = 10.0
    b1, b2 = batch(seed=3), batch(seed=4)
    plain.update(b1)
    penalised.update(b1)
    loss_plain = plain.update(b2)["actor_loss"]
    metrics = penalised.update(b2)
    assert metrics["regularization"] > 0
    assert metrics["actor_loss"] == pytest.approx(loss_plain + metrics["regularization"], rel=1e-5)


def test_critic_loss_is_the_sum_of_both_mse_by_hand():
    agent = make_agent(target_noise=0.0)
    b = batch(n=16, seed=5)
    target = agent.target_values(b).numpy()
    q = [numpy_q(agent.critic, b.obs.numpy(), b.action.numpy(), i) for i in (0, 1)]
    expected = sum(np.mean((qi - target) ** 2) for qi in q)
    assert agent.update(b)["critic_loss"] == pytest.approx(expected, rel=1e-5)


def test_observation_indices_hide_mu():
    torch.manual_seed(0)
    agent = TD3(
        LinearActor(2, 2),
        obs_dim=2,
        act_dim=2,
        config=TD3Config(critic_hidden=(4,)),
        observation_indices=[0, 1],
    )
    obs = np.array([[0.1, 0.2, 5.0]], np.float32)
    a1 = agent.act(obs)
    obs[0, 2] = -5.0
    np.testing.assert_array_equal(agent.act(obs), a1)


def test_bad_config_is_refused_with_the_field_name():
    with pytest.raises(ValueError, match=r"td3\.gamma must be in \[0, 1\]"):
        TD3Config(gamma=1.5)
    with pytest.raises(ValueError, match=r"td3\.batch_size"):
        TD3Config(batch_size=0)


def test_buffer_ring_and_fields():
    buf = ReplayBuffer(obs_dim=2, act_dim=1, capacity=5)
    for i in range(3):
        buf.add(np.full((2, 2), i), np.full((2, 1), i), [i, i], np.full((2, 2), i + 0.5), [0, 1])
    assert len(buf) == 5 and buf.position == 1
    assert buf.obs[0, 0] == 2 and buf.obs[1, 0] == 0  # the oldest entry was overwritten
    np.testing.assert_array_equal(buf.terminated, [1, 1, 0, 1, 0])
    sample = buf.sample(100, np.random.default_rng(0))
    assert sample.obs.shape == (100, 2) and sample.obs.dtype == torch.float32
    np.testing.assert_allclose(sample.next_obs[:, 0] - sample.obs[:, 0], 0.5)
    restored = ReplayBuffer(2, 1, 5)
    restored.load_state_dict(buf.state_dict())
    for f in ReplayBuffer.FIELDS:
        np.testing.assert_array_equal(getattr(restored, f), getattr(buf, f))
    with pytest.raises(ValueError, match="empty"):
        ReplayBuffer(2, 1, 5).sample(1, np.random.default_rng(0))


class NormalizedActor(LinearActor):
    """LinearActor behind a frozen InputNormalizer (what td3-tuned's MLP actor has)."""

    def __init__(self, obs_dim, act_dim):
        super().__init__(obs_dim, act_dim)
        self.norm = InputNormalizer(obs_dim)

    def forward(self, obs):
        return super().forward(self.norm(obs))


def test_fit_normalization_fits_every_normalizer_and_scales_rewards():
    torch.manual_seed(0)
    cfg = TD3Config(critic_hidden=(4,), normalize=True, target_noise=0.0)
    agent = TD3(NormalizedActor(3, 2), 3, 2, cfg, seed=1)
    b = batch(n=16, seed=6)
    raw_target = agent.target_values(b)
    rng = np.random.default_rng(0)
    obs = rng.normal(3.0, 2.0, (400, 3)).astype(np.float32)
    reward = rng.normal(-5.0, 4.0, 400)
    agent.fit_normalization(obs, reward)
    assert agent.normalization_fitted and agent.reward_scale == pytest.approx(1 / reward.std())
    for net in (agent.actor, agent.actor_target):
        torch.testing.assert_close(net.norm.mean, torch.from_numpy(obs.mean(0)))
    for net in (agent.critic, agent.critic_target):
        torch.testing.assert_close(net.obs_normalizer.std, torch.from_numpy(obs.std(0)))
    # the TD target uses the scaled reward: c r + gamma (1 - d) min Q'(s', pi'(s'))
    with torch.no_grad():
        next_q = agent.critic_target(b.next_obs, agent.actor_target(b.next_obs)).min(0).values
    expected = agent.reward_scale * b.reward + 0.99 * next_q
    torch.testing.assert_close(agent.target_values(b), expected)
    assert not torch.allclose(agent.target_values(b), raw_target)
    # the fitted state survives state_dict / load_state_dict
    other = TD3(NormalizedActor(3, 2), 3, 2, cfg, seed=2)
    other.load_state_dict(agent.state_dict())
    assert other.reward_scale == agent.reward_scale and other.normalization_fitted
    torch.testing.assert_close(other.target_values(b), agent.target_values(b))


def test_gradient_norms_are_clipped():
    agent = make_agent(max_grad_norm=1e-3)
    big = batch(n=32, seed=7)
    big = Transitions(big.obs * 50, big.action, big.reward * 1e3, big.next_obs, big.terminated)
    for _ in range(2):  # the second update also steps the actor
        agent.update(big)
    for params in (list(agent.critic.parameters()), list(agent.actor.parameters())):
        norm = torch.linalg.vector_norm(torch.stack([p.grad.norm() for p in params]))
        assert norm <= 1e-3 * (1 + 1e-4)
    unclipped = make_agent()
    for _ in range(2):
        unclipped.update(big)
    norm = torch.linalg.vector_norm(
        torch.stack([p.grad.norm() for p in unclipped.critic.parameters()])
    )
    assert norm > 1.0  # the clip above was active
    with pytest.raises(ValueError, match=r"td3\.max_grad_norm must be >= 0"):
        TD3Config(max_grad_norm=-1.0)


def test_bf16_critic_matches_fp32_within_bf16_precision_and_trains_fp32_weights():
    torch.manual_seed(0)
    fp32 = StackedQ(9, 8, (256, 256))
    bf16 = StackedQ(9, 8, (256, 256), precision="bfloat16")
    bf16.load_state_dict(fp32.state_dict())
    obs, action = torch.randn(256, 9), torch.rand(256, 8) * 2 - 1
    q32, q16 = fp32(obs, action), bf16(obs, action)
    assert q16.dtype == torch.float32
    scale = q32.abs().max()
    assert (q16 - q32).abs().max() < 2e-2 * scale  # bf16 keeps ~3 significant digits
    assert not torch.equal(q16, q32)  # the bf16 path is really taken
    q16.sum().backward()
    assert all(p.grad is not None and p.grad.dtype == torch.float32 for p in bf16.parameters())


def test_test_mode_restores_the_mode_it_found():
    agent = make_agent()
    agent.actor.eval()
    with agent.test_mode():
        assert not agent.actor.training
    assert not agent.actor.training  # it was in eval mode: it stays there
    agent.actor.train()
    agent.act(np.zeros((2, 3), np.float32))
    assert agent.actor.training


def _plain_td3_updates(agent: TD3, batches, cfg: TD3Config):
    """TD3 as usually written, from copies of the agent's networks: each critic its own MLP
    (``F.linear`` per layer), unfused Adam, a full backward per loss, a Python Polyak loop.
    Returns the online and target parameters after the updates."""
    import copy

    from torch.nn import functional as F

    def split(stack):  # StackedQ -> per critic [(W (out, in), b (out,)), ...] as leaf tensors
        return [
            [
                (
                    w[i].detach().T.clone().requires_grad_(),
                    b[i, 0].detach().clone().requires_grad_(),
                )
                for w, b in zip(stack.weights, stack.biases, strict=True)
            ]
            for i in range(stack.n_critics)
        ]

    def q(layers, obs, action):
        x = torch.cat([obs, action], dim=1)
        for j, (w, b) in enumerate(layers):
            x = F.linear(x, w, b)
            if j < len(layers) - 1:
                x = torch.relu(x)
        return x[:, 0]

    critics, targets = split(agent.critic), split(agent.critic_target)
    actor, actor_target = copy.deepcopy(agent.actor), copy.deepcopy(agent.actor_target)
    critic_params = [p for layers in critics for pair in layers for p in pair]
    critic_opt = torch.optim.Adam(critic_params, lr=cfg.critic_lr, foreach=False)
    actor_opt = torch.optim.Adam(actor.parameters(), lr=cfg.actor_lr, foreach=False)
    generator = torch.Generator().set_state(agent.generator.get_state())
    for step, b in enumerate(batches, start=1):
        with torch.no_grad():
            noise = torch.randn(b.action.shape, generator=generator) * cfg.target_noise
            noise = noise.clamp(-cfg.target_noise_clip, cfg.target_noise_clip)
            next_action = (actor_target(b.next_obs) + noise).clamp(-1, 1)
            next_q = torch.min(*(q(t, b.next_obs, next_action) for t in targets))
            target = b.reward + cfg.gamma * (1 - b.terminated) * next_q
        loss = sum(F.mse_loss(q(layers, b.obs, b.action), target) for layers in critics)
        critic_opt.zero_grad()
        loss.backward()
        critic_opt.step()
        if step % cfg.policy_delay == 0:
            actor_loss = -q(critics[0], b.obs, actor(b.obs)).mean() + actor.regularization_loss()
            actor_opt.zero_grad()
            actor_loss.backward()
            actor_opt.step()
            with torch.no_grad():
                online = [*actor.parameters(), *critic_params]
                target_params = [*actor_target.parameters()]
                target_params += [p for layers in targets for pair in layers for p in pair]
                for p, tp in zip(online, target_params, strict=True):
                    tp.copy_((1 - cfg.tau) * tp + cfg.tau * p)
    return critics, targets, actor, actor_target


def test_update_equals_td3_as_usually_written_over_several_steps():
    # The stacked critics, the one-unit output layer as a product and sum, fused Adam, the
    # actor-only gradients and the foreach Polyak step are optimisations: the numbers must be
    # TD3's, with target noise, on wide enough layers for the matmul kernels to block.
    torch.manual_seed(0)
    cfg = TD3Config(critic_hidden=(64, 48), tau=0.1, actor_lr=1e-2, critic_lr=1e-2)
    agent = TD3(LinearActor(3, 2, penalty=0.1), obs_dim=3, act_dim=2, config=cfg, seed=1)
    batches = [batch(n=32, seed=s) for s in range(6)]
    critics, targets, actor, actor_target = _plain_td3_updates(agent, batches, cfg)
    for b in batches:
        agent.update(b)
    for stack, plain in ((agent.critic, critics), (agent.critic_target, targets)):
        for i, layers in enumerate(plain):
            for (w, b), sw, sb in zip(layers, stack.weights, stack.biases, strict=True):
                torch.testing.assert_close(sw[i].detach(), w.detach().T, rtol=1e-5, atol=1e-6)
                torch.testing.assert_close(sb[i, 0].detach(), b.detach(), rtol=1e-5, atol=1e-6)
    for ours, plain in ((agent.actor, actor), (agent.actor_target, actor_target)):
        torch.testing.assert_close(ours.linear.weight, plain.linear.weight, rtol=1e-5, atol=1e-6)
    # the updates moved the networks, so the comparison is not of initial weights
    assert not torch.allclose(agent.actor.linear.weight, agent.actor_target.linear.weight)
