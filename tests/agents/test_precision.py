"""bf16 matmuls where they pay, fp32 where it matters: the precision settings of TD3."""

import pytest
import torch

from sparsepolicy import _hardware
from sparsepolicy.agents import TD3, StackedQ, TD3Config, Transitions
from sparsepolicy.policies import make_actor

OBS, ACT, BATCH = 9, 8, 256


@pytest.mark.parametrize("amx", [True, False])
def test_auto_means_bf16_exactly_where_the_cpu_has_amx(monkeypatch, amx):
    monkeypatch.setattr(_hardware, "amx_available", lambda: amx)
    assert _hardware.resolve_precision("auto") == ("bfloat16" if amx else "float32")
    assert _hardware.resolve_precision("float32") == "float32"
    assert _hardware.resolve_precision("bfloat16") == "bfloat16"
    with pytest.raises(ValueError, match="precision must be one of"):
        _hardware.resolve_precision("float16")


def test_an_unknown_precision_is_refused_naming_the_field():
    with pytest.raises(ValueError, match=r"td3\.actor_precision"):
        TD3Config(actor_precision="fp16")
    with pytest.raises(ValueError, match="precision must be one of"):
        make_actor("mlp", obs_dim=OBS, act_dim=ACT, precision="half")


def _pair(precision_module):
    """The same module in fp32 and in bf16, with identical weights."""
    fp32 = precision_module("float32")
    bf16 = precision_module("bfloat16")
    bf16.load_state_dict(fp32.state_dict())
    return fp32, bf16


def test_a_bf16_critic_keeps_q_values_of_hundreds_to_their_fraction():
    # Q of -300: in bf16 its spacing is 2, so an output in bf16 would be off by up to 1;
    # the output layer's bias is added in fp32, so only the hidden layers' rounding shows
    torch.manual_seed(0)
    fp32, bf16 = _pair(lambda p: StackedQ(OBS, ACT, (256, 256), precision=p))
    with torch.no_grad():
        for critic in (fp32, bf16):
            critic.biases[-1].fill_(-300.0)
    obs, action = torch.randn(BATCH, OBS), torch.rand(BATCH, ACT) * 2 - 1
    q32, q16 = fp32(obs, action), bf16(obs, action)
    assert q16.dtype == torch.float32
    spread = (q32 - q32.mean()).abs().max()
    assert (q16 - q32).abs().max() < 0.02 * spread  # bf16 rounding of the hidden layers
    assert (q16 - q32).abs().max() < 0.05  # not the output's bf16 spacing at -300


def test_a_bf16_mlp_actor_stays_within_bf16_precision_and_returns_fp32():
    torch.manual_seed(0)
    fp32, bf16 = _pair(lambda p: make_actor("mlp", obs_dim=OBS, act_dim=ACT, precision=p))
    obs = torch.randn(BATCH, OBS)
    a32, a16 = fp32(obs), bf16(obs)
    assert a16.dtype == torch.float32 and bf16.config()["precision"] == "bfloat16"
    assert (a16 - a32).abs().max() < 2e-2
    assert (a16 - a32).abs().max() > 0  # the products really are taken in bf16
    a16.sum().backward()
    assert all(p.grad.dtype == torch.float32 for p in bf16.parameters())


def _agent(precision):
    torch.manual_seed(0)
    actor = make_actor("mlp", obs_dim=OBS, act_dim=ACT, precision=precision)
    cfg = TD3Config(critic_precision=precision, actor_precision=precision, policy_delay=1)
    return TD3(actor, OBS, ACT, cfg, seed=3)


def _batch(seed=0):
    g = torch.Generator().manual_seed(seed)
    return Transitions(
        obs=torch.randn(BATCH, OBS, generator=g),
        action=torch.rand(BATCH, ACT, generator=g) * 2 - 1,
        reward=torch.randn(BATCH, generator=g) - 3.0,
        next_obs=torch.randn(BATCH, OBS, generator=g),
        terminated=torch.zeros(BATCH),
    )


def _gradients(agent, batch):
    """The critic's and the actor's loss gradients, flattened, at the agent's weights."""
    critic = agent.critic
    q = critic(agent.critic_view(batch.obs), batch.action)
    target = agent.target_values(batch)
    loss = ((q - target) ** 2).mean(dim=1).sum()
    critic_grad = torch.autograd.grad(loss, list(critic.parameters()))
    actor_loss = -critic.q1(batch.obs, agent.actor(batch.obs)).mean()
    actor_grad = torch.autograd.grad(actor_loss, list(agent.actor.parameters()))
    flat = [torch.cat([g.flatten() for g in grads]) for grads in (critic_grad, actor_grad)]
    return loss.detach(), actor_loss.detach(), *flat


def test_bf16_updates_follow_the_fp32_updates_within_bf16_precision():
    fp32, bf16 = _agent("float32"), _agent("bfloat16")
    for name in ("actor", "critic", "actor_target", "critic_target"):
        getattr(bf16, name).load_state_dict(getattr(fp32, name).state_dict())
    batch = _batch()
    # the same target noise: both generators start from the same seed
    loss32, aloss32, cg32, ag32 = _gradients(fp32, batch)
    loss16, aloss16, cg16, ag16 = _gradients(bf16, batch)
    assert loss16.dtype == aloss16.dtype == torch.float32
    assert abs(loss16 - loss32) < 2e-2 * loss32
    assert abs(aloss16 - aloss32) < 2e-2 * abs(aloss32)
    for g16, g32 in ((cg16, cg32), (ag16, ag32)):
        assert torch.nn.functional.cosine_similarity(g16, g32, dim=0) > 0.99
    # and over many steps on one batch the two agents' values stay together
    for agent in (fp32, bf16):
        for _ in range(30):
            agent.update(batch)
    q32 = fp32.critic(batch.obs, batch.action)
    q16 = bf16.critic(batch.obs, batch.action)
    assert (q16 - q32).abs().max() < 0.05 * q32.abs().max()
    assert all(p.dtype == torch.float32 for p in bf16.critic.parameters())
    state = bf16.critic_optimizer.state_dict()["state"]
    assert all(v["exp_avg"].dtype == torch.float32 for v in state.values())
