"""External tasks for the tests: module-level factories, so that worker processes rebuild them."""

import os
import time

import gymnasium as gym
import numpy as np

from sparsepolicy.envs import ExternalTask, ParameterSpace

#: A parameter in [0, 2], trained on 0.5 and 1, extrapolated beyond 1.
DRIFT = ParameterSpace(names=("k",), low=(0.0,), high=(2.0,), grid=((0.5, 1.0),), obs_scale=(1.0,))


class Drift(gym.Env):
    """``x1' = (1 + 0.1 k) x1 + 0.5 u``, ``x2' = 0.5 x2``, ``u`` in ``[-2, 2]``; ``c1 = x . x``
    (unstable without control for ``k > 0``).

    Args:
        k: The parameter (its constructor keyword).
        sleep: Seconds each step waits (a slow simulator that keeps no core busy).
        fail_at: ``(step, how)``: at that step of an episode ``"raise"``, ``"exit"`` (the
            process dies) or ``"hang"``.
    """

    def __init__(self, k: float = 1.0, sleep: float = 0.0, fail_at=None):
        self.k, self.sleep, self.fail_at = k, sleep, fail_at
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (2,), np.float32)
        self.action_space = gym.spaces.Box(-2.0, 2.0, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        if options and "mu" in options:
            self.k = float(options["mu"][0])
        self.x = self.np_random.uniform(-1, 1, 2)
        self.t = 0
        return self.x.astype(np.float32), {}

    def step(self, action):
        self.t += 1
        if self.fail_at is not None and self.t == self.fail_at[0]:
            how = self.fail_at[1]
            if how == "raise":
                raise RuntimeError("the solver diverged")
            if how == "exit":
                os._exit(3)
            time.sleep(3600)
        if self.sleep:
            time.sleep(self.sleep)
        cost = float(self.x @ self.x)
        self.x = self.x * np.array([1 + 0.1 * self.k, 0.5]) + np.array([0.5, 0.0]) * action[0]
        return self.x.astype(np.float32), -cost, False, False, {"x_cost": cost}


def make_drift(mu) -> Drift:
    return Drift(k=float(mu[0]))


def make_slow_drift(mu) -> Drift:
    return Drift(k=float(mu[0]), sleep=0.02)


def make_failing_drift(mu, how="exit") -> Drift:
    return Drift(k=float(mu[0]), fail_at=(5, how))


def drift_task(make=make_drift, **fields) -> ExternalTask:
    return ExternalTask(make, DRIFT, **{"max_episode_steps": 20, "name": "drift", **fields})


def make_deaf_drift(mu) -> Drift:
    """A factory that forgets its parameter."""
    return Drift(k=1.0)


#: The drift task with named signals, reached as ``--env task_envs:drift`` (sweeps, Ray).
drift = drift_task(observation_names=("x1", "x2"), action_names=("u",))


#: The ring's growth rate ``g``, trained on 0.5 and 1.
RING = ParameterSpace(names=("g",), low=(0.0,), high=(2.0,), grid=((0.5, 1.0),), obs_scale=(1.0,))


class Ring(gym.Env):
    """Six cells on a ring, diffusing and growing, each with its own actuator:
    ``x_j' = x_j + 0.2 (x_{j-1} - 2 x_j + x_{j+1}) + 0.05 g x_j + 0.3 u_j``, ``u`` in
    ``[-1, 1]``; ``c1 = mean x^2`` (``info["cost"]``). Unstable without control for ``g > 0``:
    a known answer for a sensor model shared by the sensors."""

    def __init__(self):
        self.g = 1.0
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (6,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (6,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.g = float(options["mu"][0]) if options and "mu" in options else 1.0
        self.x = self.np_random.uniform(-1, 1, 6)
        return self.x.astype(np.float32), {}

    def step(self, action):
        cost = float(np.mean(self.x**2))
        x = self.x
        laplacian = np.roll(x, 1) - 2 * x + np.roll(x, -1)
        self.x = x + 0.2 * laplacian + 0.05 * self.g * x + 0.3 * np.asarray(action, np.float64)
        return self.x.astype(np.float32), -cost, False, False, {"cost": cost}


def make_ring() -> Ring:
    return Ring()


#: Each actuator's window: the cell to its left, its own, the one to its right.
RING_WINDOWS = [[(j - 1) % 6, j, (j + 1) % 6] for j in range(6)]


def ring_task(**fields) -> ExternalTask:
    from sparsepolicy.envs import TaskLayout

    return ExternalTask(
        make_ring,
        RING,
        **{
            "max_episode_steps": 40,
            "name": "ring",
            "mu_via": "reset",
            "cost": "cost",
            "layout": TaskLayout(RING_WINDOWS, ("mL1", "m0", "mR1")),
            **fields,
        },
    )


class HiddenOscillator(gym.Env):
    """``x1' = x1 + 0.1 x2``, ``x2' = x2 - 0.1 (1 + 0.1 w) x1 + 0.1 u``, only ``x1`` observed:
    ``x1_{n+1} - x1_n = x1_n - (1.01 + 0.001 w) x1_{n-1} + 0.01 u_{n-1}`` needs the past."""

    def __init__(self):
        self.w = 1.0
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (1,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.w = float(options["mu"][0]) if options and "mu" in options else 1.0
        self.x = self.np_random.uniform(-1, 1, 2)
        return self.x[:1].astype(np.float32), {}

    def step(self, action):
        cost = float(self.x[0] ** 2)
        x1, x2 = self.x
        self.x = np.array(
            [x1 + 0.1 * x2, x2 - 0.1 * (1 + 0.1 * self.w) * x1 + 0.1 * float(action[0])]
        )
        return self.x[:1].astype(np.float32), -cost, False, False, {}


def make_hidden_oscillator() -> HiddenOscillator:
    return HiddenOscillator()


def hidden_oscillator_task() -> ExternalTask:
    return ExternalTask(
        make_hidden_oscillator, RING, max_episode_steps=200, name="oscillator", mu_via="reset"
    )
