"""Clear errors for bad input, time limits as truncations, blow-up handling (check_env: every
registered PDE, tests/envs/test_registry.py)."""

import gymnasium as gym
import numpy as np
import pytest

import sparsepolicy  # noqa: F401
from sparsepolicy.envs import ConvectionDiffusionReaction, ParametricPDEEnv, PDEBlowUp, make_vec

IDS = ["sparsepolicy/KuramotoSivashinsky-v0", "sparsepolicy/ConvectionDiffusionReaction-v0"]


def test_time_limit_is_truncation_through_gym_make():
    env = gym.make(IDS[1])
    env.reset(seed=0)
    for step in range(50):
        _, _, terminated, truncated, _ = env.step(np.zeros(8, np.float32))
        assert not terminated
        assert truncated == (step == 49)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"mu": 0.3}, r"mu outside the admissible range.*mu in \[-0\.25, 0\.25\]"),
        ({"mu": float("nan")}, "finite"),
        ({"solver": "rk45"}, r"solver must be one of \['cnab2', 'etdrk4'\]"),
        ({"sensor_noise": -1.0}, "sensor_noise"),
        ({"sensor_noise": float("inf")}, "sensor_noise"),
        ({"initial_condition": "sine"}, "initial_condition"),
    ],
)
def test_bad_construction_arguments(kwargs, message):
    with pytest.raises(ValueError, match=message):
        gym.make(IDS[0], **kwargs)


def test_bad_cdr_parameter_and_solver():
    with pytest.raises(ValueError, match="nu"):
        gym.make(IDS[1], mu=[0.0, 0.2, 0.2])
    with pytest.raises(ValueError, match="3 value"):
        gym.make(IDS[1], mu=0.1)
    with pytest.raises(ValueError, match=r"solver must be one of \['exact'\]"):
        gym.make(IDS[1], solver="cnab2")


@pytest.mark.parametrize(
    "action, message",
    [
        (np.zeros(7, np.float32), r"shape \(8,\)"),
        (np.zeros((1, 8), np.float32), r"shape \(8,\)"),
        (np.full(8, np.nan, np.float32), "finite"),
        (np.full(8, 1.5, np.float32), r"\[-1, 1\]"),
        ("left", "numeric"),
    ],
)
def test_bad_actions(action, message):
    env = gym.make(IDS[0], mu=0.0)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=message):
        env.step(action)


def test_bad_reset_options_and_vector_actions():
    env = gym.make(IDS[0])
    with pytest.raises(ValueError, match="options"):
        env.reset(options={"nu": 1})
    with pytest.raises(ValueError, match="options\\['mu'\\]"):
        env.reset(options={"mu": 1.0})
    vec = make_vec(IDS[0], 2)
    vec.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(2, 8\)"):
        vec.step(np.zeros(8, np.float32))
    with pytest.raises(ValueError, match="num_envs"):
        make_vec(IDS[0], 0)
    with pytest.raises(ValueError, match="env_id"):
        make_vec("CartPole-v1", 2)
    with pytest.raises(ValueError, match="autoreset_mode"):
        make_vec(IDS[0], 2, autoreset_mode="sometimes")


class FragileCDR(ConvectionDiffusionReaction):
    """CDR with a low blow-up bound, to exercise the last guard: its warm-up at
    ``mu = (0.001, 0.1, 0.35)`` peaks at 2.8, and all actuators at +1 cross 4 in 3 steps."""

    def __init__(self, blowup_bound: float = 4.0):
        super().__init__()
        self.blowup_bound = blowup_bound


def test_blowup_terminates_with_flag_and_a_penalty_that_never_pays():
    env = ParametricPDEEnv(pde=FragileCDR(), mu=[0.001, 0.1, 0.35])
    env.reset(seed=0)
    pde = env.pde
    for step in range(50):
        obs, reward, terminated, truncated, info = env.step(np.ones(8, np.float32))
        if terminated:
            break
    assert terminated and info["blowup"] and not truncated
    steps_left = pde.timeline.n_control_steps - step
    assert reward == pytest.approx(-steps_left * pde.reward_bound())
    assert reward < -steps_left * (pde.blowup_bound**2)  # worse than any continuation
    assert np.all(np.isfinite(obs))
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(8, np.float32))


def test_a_state_past_the_bound_before_control_starts_is_the_pdes_blow_up():
    env = ParametricPDEEnv(pde=FragileCDR(blowup_bound=1.5), mu=[0.001, 0.1, 0.35])
    with pytest.raises(
        PDEBlowUp,
        match=r"mu=\[0.001, 0.1, 0.35\], max \|y\| = 2.8 > "
        r"blowup_bound = 1.5 after the 50 uncontrolled warm-up steps",
    ):
        env.reset(seed=0)
