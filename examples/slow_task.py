"""A slow simulator: each step waits 20 ms (a CFD solver's time step, a socket, a file), the
cores idle. Stepped in worker processes, the waits overlap."""

import time

import gymnasium as gym
import numpy as np

from sparsepolicy.envs import ExternalTask, ParameterSpace


class SlowDecay(gym.Env):
    """``x' = x - 0.1 k x + 0.1 u`` on 4 signals, each step taking ``wait`` seconds."""

    def __init__(self, k: float, wait: float = 0.02):
        self.k, self.wait = k, wait
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (4,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (4,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x = self.np_random.normal(size=4)
        return self.x.astype(np.float32), {}

    def step(self, action):
        time.sleep(self.wait)  # the external solver's time
        cost = float(self.x @ self.x)
        self.x = self.x - 0.1 * self.k * self.x + 0.1 * np.asarray(action, np.float64)
        return self.x.astype(np.float32), -cost, False, False, {}


def make_slow(mu):
    return SlowDecay(k=float(mu[0]))


slow = ExternalTask(
    make_slow,
    ParameterSpace(("k",), (0.0,), (2.0,), ((0.5, 1.0),), (1.0,)),
    max_episode_steps=50,
    name="slow",
    workers=4,  # the default: four worker processes step the sub-envs
)
