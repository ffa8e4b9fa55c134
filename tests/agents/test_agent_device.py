"""The agents on a torch device: moved before they learn, batches and observations crossing to
it, actions back. The CUDA tests run where CUDA is; the rest holds on every machine."""

import numpy as np
import pytest
import torch
from tiny import LinearActor, batch

from sparsepolicy.agents import TD3, ReplayBuffer, TD3Config
from sparsepolicy.experiments import preset, train
from sparsepolicy.policies import load_actor

CUDA = pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")


def _td3(seed=0, **config):
    return TD3(LinearActor(3, 2), 3, 2, TD3Config(**config), seed=seed)


def test_an_agent_moves_before_it_learns_and_not_after():
    agent = _td3()
    assert agent.to("cpu") is agent and agent.device == torch.device("cpu")
    agent.update(batch())
    agent.to("cpu")  # where it is: nothing to move
    with pytest.raises(ValueError, match="before its first update"):
        agent.to("meta")


def test_moving_keeps_the_parameters_the_optimisers_hold(monkeypatch):
    agent = _td3()
    held = {id(p) for group in agent.critic_optimizer.param_groups for p in group["params"]}
    # "meta", a device with no storage, is enough to see what moves; it has no generator
    generator = torch.Generator
    monkeypatch.setattr(torch, "Generator", lambda device="cpu": generator())
    agent.to("meta")
    assert all(p.device.type == "meta" for p in agent.critic.parameters())
    assert all(p.device.type == "meta" for p in agent.actor_target.parameters())
    assert held == {id(p) for p in agent.critic.parameters()}


def test_the_replay_buffer_hands_batches_where_they_are_asked_for():
    buf = ReplayBuffer(3, 2, 10)
    buf.add(np.ones((4, 3)), np.zeros((4, 2)), np.ones(4), np.ones((4, 3)), np.zeros(4))
    rng = np.random.default_rng(0)
    assert buf.sample(5, rng).obs.device.type == "cpu"
    assert buf.sample(5, rng, "meta").reward.device.type == "meta"


def test_a_run_refuses_a_device_it_does_not_have_naming_the_field(tmp_path):
    with pytest.raises(ValueError, match="device must be a torch device name"):
        preset("smoke", "ks", device="gpu0")
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match=r"device 'cuda' is not available here"):
            train(preset("smoke", "ks", device="cuda"), tmp_path / "run")


@CUDA
def test_a_td3_step_on_cuda_follows_the_cpu_step():
    cpu, gpu = _td3(target_noise=0.0), _td3(target_noise=0.0)
    gpu.to("cuda")
    b = batch(n=64)
    metrics_cpu, metrics_gpu = cpu.update(b), gpu.update(b.to("cuda"))
    assert abs(metrics_cpu["critic_loss"] - metrics_gpu["critic_loss"]) < 1e-4
    obs = np.random.default_rng(1).normal(size=(5, 3)).astype(np.float32)
    np.testing.assert_allclose(gpu.act(obs), cpu.act(obs), atol=1e-5)


@CUDA
@pytest.mark.parametrize("agent", ["l0-poly-td3", "l0-local-td3", "sac", "ppo"])
def test_a_run_learns_on_cuda_and_writes_a_cpu_law(tmp_path, agent):
    config = preset("smoke", "ks", agent=agent, device="cuda", env_device="cuda")
    run = train(config, tmp_path / "run")
    actor = load_actor(run / "actor.safetensors")
    assert next(actor.parameters()).device.type == "cpu"
    assert (run / "eval.csv").is_file()
