"""The local critic: one Q network shared by the actuators, Q the mean of its values over them.

Known answers: the hand-gathered mean, invariance under the shifts of a layout without local
parameters, and the same Q for a periodic state on a domain eight times larger."""

import numpy as np
import pytest
import torch

from sparsepolicy.agents import LocalQ
from sparsepolicy.agents.critics import fit_normalizers
from sparsepolicy.envs import local_actor_layout, pde_entry
from sparsepolicy.experiments.build import build_agent, local_critic_inputs
from sparsepolicy.experiments.config import TrainConfig
from sparsepolicy.policies import InputNormalizer, local_inputs_matrix


def local_config(env: str, agent: str = "l0-local-td3", **td3) -> TrainConfig:
    return TrainConfig.from_dict({"env": env, "agent": agent, "td3": {"critic": "local", **td3}})


def ks_critic(env: str = "ks", agent: str = "l0-local-td3", window: int = 5, seed: int = 0):
    config = local_config(env, agent, critic_window=window, critic_hidden=[16, 8])
    inputs = local_critic_inputs(config, config.pde_entry.pde)
    torch.manual_seed(seed)
    return LocalQ(inputs, config.pde_entry.pde.n_actuators, hidden=(16, 8))


def test_q_is_the_mean_over_actuators_of_the_shared_network_on_each_window_and_the_means():
    critic = ks_critic(window=5)
    layout = local_actor_layout(pde_entry("ks").pde, 5)
    obs, action = torch.randn(6, 9), torch.rand(6, 8) * 2 - 1
    fc_fs = torch.as_tensor(np.asarray(layout["parameter_weights"])[:, :, 0], dtype=torch.float32)
    local = [
        torch.cat([obs[:, window], obs[:, 8:9] * fc_fs[i]], dim=1)
        for i, window in enumerate(layout["sensor_windows"])
    ]
    mean_local, mean_action = torch.stack(local).mean(0), action.mean(1, keepdim=True)
    expected = torch.stack(
        [
            critic.q(torch.cat([z, mean_local], 1), torch.cat([action[:, [i]], mean_action], 1))
            for i, z in enumerate(local)
        ]
    ).mean(0)  # (n_critics, B)
    torch.testing.assert_close(critic(obs, action), expected, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(critic.q1(obs, action), expected[0], rtol=1e-5, atol=1e-6)


def test_a_blind_local_critic_is_invariant_under_every_shift_of_the_actuators():
    critic = ks_critic(agent="td3-no-param")
    assert critic.n_local == 5  # the window only: the blind agent's critic sees no parameter
    obs, action = torch.randn(5, 8), torch.randn(5, 8).clamp(-1, 1)
    q = critic(obs, action)
    for shift in range(1, 8):
        moved = critic(torch.roll(obs, shift, 1), torch.roll(action, shift, 1))
        torch.testing.assert_close(moved, q, rtol=1e-5, atol=1e-6)


def test_the_same_weights_read_a_domain_eight_times_larger_and_a_periodic_state_scores_the_same():
    small, large = ks_critic("ks"), ks_critic("ks-176", seed=1)
    large.load_state_dict(small.state_dict())  # no weight depends on the number of actuators
    assert large.n_actuators == 64
    obs, action = torch.randn(3, 9), torch.randn(3, 8).clamp(-1, 1)
    obs[:, 8] = 0.0  # no forcing: the local parameters are 0 at every size
    tiled = torch.cat([obs[:, :8].repeat(1, 8), obs[:, 8:]], dim=1)
    torch.testing.assert_close(
        large(tiled, action.repeat(1, 8)), small(obs, action), rtol=1e-5, atol=1e-6
    )


def test_the_normaliser_is_fitted_to_the_local_rows_and_the_time_column_reaches_every_actuator():
    inputs = local_inputs_matrix(
        4,
        np.array([[3, 0, 1], [0, 1, 2], [1, 2, 3], [2, 3, 0]]),
        np.zeros(0, int),
        np.zeros((4, 0, 0)),
    )
    critic = LocalQ(inputs, 4, n_global=1, hidden=(8,), normalize_inputs=True)
    obs = torch.randn(50, 5) * torch.tensor([1.0, 2.0, 3.0, 4.0, 0.1]) + 7.0
    fit_normalizers([critic], obs)
    normalizer = next(m for m in critic.modules() if isinstance(m, InputNormalizer))
    rows = critic.local_observations(obs)
    assert rows.shape == (200, 3 + 3 + 1)  # the window, its mean over actuators, the time
    torch.testing.assert_close(normalizer.mean, rows.mean(0), rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(rows[:, 6], obs[:, 4].repeat_interleave(4))


def test_the_config_names_a_wrong_critic_or_window():
    with pytest.raises(ValueError, match=r"td3.critic must be one of \['global', 'local'\]"):
        TrainConfig.from_dict({"td3": {"critic": "shared"}})
    config = local_config("ks", critic_window=9)
    with pytest.raises(ValueError, match=r"td3.critic_window: window must be an integer in \[1, "):
        build_agent(config, config.pde_entry.pde)
