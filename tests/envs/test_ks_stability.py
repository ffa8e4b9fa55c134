"""KS under saturated actuation: finite, never terminated, exact mean balance (SPEC section 2)."""

import gymnasium as gym
import numpy as np
import pytest

import sparsepolicy  # noqa: F401  (registers the ids)
from sparsepolicy.envs import CNAB2, KuramotoSivashinsky


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_saturated_episode_stays_finite_and_mean_follows_the_actuation(sign):
    env = gym.make("sparsepolicy/KuramotoSivashinsky-v0", mu=0.2)
    _, info = env.reset(seed=0)
    pde = env.unwrapped.pde
    mean_u = sign * np.mean(pde.actuators.sum(axis=0))  # d/dt mean(y) = mean(u)
    mean0 = np.mean(info["state"])
    action = np.full(8, sign, dtype=np.float32)
    for step in range(1, 1001):
        obs, reward, terminated, truncated, info = env.step(action)
        assert np.all(np.isfinite(info["state"])) and not terminated and not info["blowup"]
        expected = mean0 + step * pde.timeline.control_dt * mean_u
        assert np.mean(info["state"]) == pytest.approx(expected, abs=1e-9 * max(1, abs(expected)))
    assert truncated
    assert abs(np.mean(info["state"])) > 45  # the regime where the authors' scheme overflows


def test_refinement_is_inactive_in_the_normal_regime_and_active_when_saturated():
    pde = KuramotoSivashinsky()
    solver = CNAB2(pde)
    import torch

    normal = torch.as_tensor(3.0 * np.sin(2 * np.pi * pde.grid.x / pde.grid.length))[None]
    lifted = normal + 50.0
    assert solver.levels(normal.abs().amax(1).numpy()).item() == 0
    assert solver.levels(lifted.abs().amax(1).numpy()).item() >= 2
    assert solver.levels(np.array([np.nan])).item() == 0


def test_refined_solution_converges_at_second_order_in_the_lifted_regime():
    # At mean(y) = 50 (where the authors' step overflows) the refined scheme is not only stable
    # but converges: halving the CFL bound divides the error by about 4.
    import torch

    pde = KuramotoSivashinsky()
    rng = np.random.default_rng(0)
    y0 = KuramotoSivashinsky(initial_condition="random").initial_condition(rng) + 50.0
    Y0 = torch.fft.rfft(torch.as_tensor(y0))[None]
    zero = torch.zeros_like(Y0)

    def solve(cfl_max):
        return CNAB2(pde, cfl_max=cfl_max).advance(Y0, pde.linear_symbol(None), zero, 20)[1]

    reference = solve(1 / 16)
    errors = [torch.max(torch.abs(solve(c) - reference)).item() for c in (1.0, 0.5, 0.25)]
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    assert np.all(ratios > 3.0), (errors, ratios)
