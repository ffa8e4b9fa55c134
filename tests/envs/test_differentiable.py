"""The differentiable control step: the env's values, and gradients that finite differences
confirm."""

import numpy as np
import pytest
import torch

from sparsepolicy.envs import DifferentiableControl, make_vec, pde_entry


def _rollout_pair(name: str, n_envs: int = 3, steps: int = 12, seed: int = 4):
    """The env's rewards and states over ``steps`` random actions, and the differentiable
    step's from the same reset."""
    env = make_vec(
        pde_entry(name).env_id, n_envs, autoreset_mode="Disabled", max_episode_steps=steps
    )
    _, info = env.reset(seed=seed)
    control = env.control
    dynamics = DifferentiableControl(control.pde, control.solver)
    state = dynamics.state(control.Y.clone())
    terms = dynamics.terms(torch.as_tensor(info["mu"]))
    rng = np.random.default_rng(seed)
    env_rewards, env_states, rewards, states, observations = [], [], [], [], []
    for _ in range(steps):
        action = rng.uniform(-1, 1, (n_envs, control.pde.n_actuators)).astype(np.float32)
        obs, reward, _, _, info = env.step(action)
        env_rewards.append(reward)
        env_states.append(info["state"])
        result = dynamics.step(state, torch.as_tensor(action), terms)
        state = result.state
        rewards.append(result.reward.numpy())
        states.append(state.y.numpy())
        observations.append((obs, dynamics.observe(state, terms).numpy()))
    return (
        (np.array(env_rewards), np.array(env_states)),
        (np.array(rewards), np.array(states)),
        observations,
    )


@pytest.mark.parametrize("name", ["ks", "cdr", "fisher-kpp"])
def test_steps_equal_the_env_steps(name):
    # KS: the env's compiled kernel against the torch path; CDR: the exact propagator with an
    # increment forcing; Fisher-KPP: the bilinear actuation with a parametric flux scale.
    (env_r, env_y), (r, y), observations = _rollout_pair(name)
    np.testing.assert_allclose(r, env_r, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(y, env_y, rtol=1e-9, atol=1e-11)
    for env_obs, obs in observations:  # float32 observations of the same states
        np.testing.assert_allclose(obs, env_obs, rtol=1e-6, atol=1e-6)
    assert np.abs(np.diff(env_y, axis=0)).max() > 1e-3  # the states moved


def _ks_return(actions, mu, steps=2):
    env = make_vec(pde_entry("ks").env_id, 2, autoreset_mode="Disabled")
    env.reset(seed=0, options={"mu": np.array([[-0.2], [0.2]])})
    dynamics = DifferentiableControl(env.control.pde, env.control.solver)
    state = dynamics.state(env.control.Y.clone())
    terms = dynamics.terms(mu)
    total = 0.0
    for t in range(steps):
        result = dynamics.step(state, torch.tanh(actions[t]), terms)
        state, total = result.state, total + result.reward
    return total + state.y.square().mean(dim=1)


def test_gradients_of_a_ks_return_match_finite_differences():
    # The return of 2 control steps (60 CNAB2 sub-steps) and the final state cost, with
    # respect to every action and to the forcing amplitude mu.
    g = torch.Generator().manual_seed(0)
    actions = (0.5 * torch.randn(2, 2, 8, generator=g, dtype=torch.float64)).requires_grad_()
    mu = torch.tensor([[-0.2], [0.2]], dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(_ks_return, (actions, mu), eps=1e-6, atol=1e-6, rtol=1e-4)
    # and the gradient is not trivially zero
    grad_a, grad_mu = torch.autograd.grad(_ks_return(actions, mu).sum(), (actions, mu))
    assert grad_a.abs().min() > 0 and grad_mu.abs().min() > 0


def test_the_fused_solver_steps_differentiably_on_the_torch_path():
    env = make_vec(pde_entry("ks").env_id, 1, autoreset_mode="Disabled")
    solver = env.control.solver
    torch_path = solver.differentiable()
    assert torch_path is not solver  # the compiled kernel goes around autograd
    assert torch_path.differentiable() is torch_path
    cdr = make_vec(pde_entry("cdr").env_id, 1, autoreset_mode="Disabled").control.solver
    assert cdr.differentiable() is cdr


def test_polynomial_flux_is_horners_value_with_the_idle_operations_left_out():
    # The flux skips the products by 1 and sums with 0 of a plain Horner: the same values, bit
    # for bit, on every built-in flux and on a full cubic; and KS's y^2 is one operation.
    from torch.utils._python_dispatch import TorchDispatchMode

    from sparsepolicy.envs import (
        AllenCahn,
        Burgers,
        FisherKPP,
        KortewegDeVries,
        KuramotoSivashinsky,
    )

    y = torch.randn(6, 64, dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    fluxes = {(0.3, -2.0, 0.5, 0.25), (2.0, 0.0), (0.0, 1.0)}
    fluxes |= {c.polynomial_flux for c in (AllenCahn, Burgers, FisherKPP, KortewegDeVries)}
    pde = KuramotoSivashinsky()
    for coefficients in fluxes:
        pde.polynomial_flux = coefficients  # on this instance only
        horner = torch.zeros_like(y)
        for c in reversed(coefficients):
            horner = horner * y + c
        assert torch.equal(pde.flux(y), horner), coefficients

    class Count(TorchDispatchMode):
        calls = 0

        def __torch_dispatch__(self, func, types, args=(), kwargs=None):
            Count.calls += 1
            return func(*args, **(kwargs or {}))

    ks = KuramotoSivashinsky()
    with Count():
        ks.flux(y)
    assert Count.calls == 1
