"""The device path of the environments: the solvers' torch step, wherever torch runs.

On the CPU the torch path must reproduce the compiled kernels over a whole episode (that is
what a GPU runs); on a machine with CUDA the GPU env must reproduce the CPU env."""

import numpy as np
import pytest
import torch

from sparsepolicy.envs import ParametricPDEVectorEnv, check_device
from sparsepolicy.envs.solvers import CNAB2

N_ENVS = 6


def _episode(env, seed=5, steps=None):
    """Observations, rewards and final states of one episode of seeded random actions."""
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    observations, rewards = [obs], []
    steps = steps or env.control.max_episode_steps
    for _ in range(steps):
        action = rng.uniform(-1, 1, (env.num_envs, env.pde.n_actuators)).astype(np.float32)
        obs, reward, terminated, truncated, info = env.step(action)
        observations.append(obs)
        rewards.append(reward)
    return np.stack(observations), np.stack(rewards), info["state"]


@pytest.mark.parametrize("pde", ["ks", "burgers", "fisher-kpp"])
def test_the_torch_step_on_the_cpu_equals_the_compiled_step_over_an_episode(pde):
    compiled = ParametricPDEVectorEnv(N_ENVS, pde, autoreset_mode="Disabled")
    generic = ParametricPDEVectorEnv(N_ENVS, pde, autoreset_mode="Disabled")
    generic.control.solver = CNAB2(generic.pde, compiled=False)
    assert compiled.control.solver._plan is not None and generic.control.solver._plan is None
    obs_a, rew_a, state_a = _episode(compiled)
    obs_b, rew_b, state_b = _episode(generic)
    np.testing.assert_allclose(state_b, state_a, rtol=0, atol=1e-10)
    np.testing.assert_allclose(rew_b, rew_a, rtol=0, atol=1e-10)
    np.testing.assert_allclose(obs_b, obs_a, rtol=0, atol=1e-6)  # float32 observations


def test_a_solver_on_another_device_takes_the_torch_path():
    env = ParametricPDEVectorEnv(2, "ks", device="cpu")
    assert env.control.solver._plan is not None  # the CPU keeps the compiled kernel
    solver = CNAB2(env.pde, device="meta")  # any non-CPU device
    assert solver._plan is None and solver.G.device.type == "meta"


def test_an_unavailable_or_unknown_device_is_refused_naming_what_is_available():
    with pytest.raises(ValueError, match="torch device"):
        check_device("gpu0")
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match=r"device 'cuda' is not available here.*'cpu'"):
            ParametricPDEVectorEnv(2, "ks", device="cuda")


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
@pytest.mark.parametrize("pde", ["ks", "cdr", "kdv"])
def test_the_cuda_env_equals_the_cpu_env_over_an_episode(pde):
    cpu = ParametricPDEVectorEnv(N_ENVS, pde, autoreset_mode="Disabled")
    gpu = ParametricPDEVectorEnv(N_ENVS, pde, autoreset_mode="Disabled", device="cuda")
    assert gpu.control.Y.device.type == "cuda"
    obs_a, rew_a, state_a = _episode(cpu)
    obs_b, rew_b, state_b = _episode(gpu)
    np.testing.assert_allclose(state_b, state_a, rtol=0, atol=1e-9)
    np.testing.assert_allclose(rew_b, rew_a, rtol=0, atol=1e-9)
