"""Gymnasium environments for the controlled parametric PDEs."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import torch

from sparsepolicy.envs.core import BatchedControl
from sparsepolicy.envs.pde import ParametricPDE
from sparsepolicy.envs.registry import pde_entry
from sparsepolicy.envs.solvers import make_solver

__all__ = ["ParametricPDEEnv", "build_control", "check_device", "check_options"]


def build_control(
    pde: str | ParametricPDE,
    num_envs: int,
    mu: float | Sequence[float] | None = None,
    sensor_noise: float | Sequence[float] = 0.0,
    solver: str | None = None,
    max_episode_steps: int | None = None,
    num_threads: int = 1,
    device: str | torch.device = "cpu",
    **pde_kwargs: Any,
) -> BatchedControl:
    """Build the batched control task shared by :class:`ParametricPDEEnv` and the vector env.

    Args:
        pde: A registered PDE's name (:func:`sparsepolicy.envs.pde_entry`: ``"ks"``,
            ``"cdr"``, ``"module:Factory"``) or a :class:`ParametricPDE` instance.
        num_envs: Number of episodes simulated together.
        mu: Fix the parameter (a float for KS, ``[nu, c, r]`` for CDR); ``None`` draws the
            training grid at every reset.
        sensor_noise: Std of Gaussian noise on the sensor readings, or one per episode
            ``(num_envs,)``.
        solver: Solver name (PDE default if ``None``): ``"cnab2"`` or ``"etdrk4"`` for KS.
        max_episode_steps: Episode length in control steps (default: the PDE's time line).
        num_threads: Threads of the compiled KS kernel (pays for large batches on idle cores).
        device: Where the states are stepped: ``"cpu"`` (the compiled kernels where the PDE
            has them), or a torch device such as ``"cuda"`` (the solvers' torch path there;
            observations and rewards still come back as numpy).
        **pde_kwargs: Passed to the PDE constructor (e.g. ``initial_condition="random"`` for KS).
    """
    if isinstance(pde, str):
        pde = pde_entry(pde).make(**pde_kwargs)
    elif not isinstance(pde, ParametricPDE):
        raise ValueError(f"pde must be a PDE name or a ParametricPDE; got {pde!r}")
    elif pde_kwargs:
        raise ValueError(f"unexpected arguments for a PDE instance: {sorted(pde_kwargs)}")
    solver = solver if solver is not None else pde.default_solver
    solver = make_solver(solver, pde, tuple(pde.solvers), num_threads, check_device(device))
    return BatchedControl(pde, solver, num_envs, mu, sensor_noise, max_episode_steps)


def check_device(device: str | torch.device) -> torch.device:
    """``device`` as a ``torch.device`` that this torch build can use.

    Raises:
        ValueError: not a device name, or a device this machine or torch build lacks.
    """
    try:
        device = torch.device(device)
    except (RuntimeError, TypeError) as err:
        raise ValueError(f"device must be a torch device such as 'cpu' or 'cuda'; {err}") from err
    available = {
        "cpu": True,
        "cuda": torch.cuda.is_available(),
        "mps": getattr(torch.backends, "mps", None) is not None
        and torch.backends.mps.is_available(),
    }
    if not available.get(device.type, False):
        usable = [name for name, ok in available.items() if ok]
        raise ValueError(f"device {str(device)!r} is not available here; available: {usable}")
    return device


def observation_space(control: BatchedControl) -> gym.spaces.Box:
    """Sensors then scaled parameters, float32, bounded only by the float32 range."""
    big = np.finfo(np.float32).max
    return gym.spaces.Box(-big, big, shape=(control.obs_dim,), dtype=np.float32)


def action_space(control: BatchedControl) -> gym.spaces.Box:
    """Normalised actuator amplitudes in ``[-1, 1]``, float32."""
    return gym.spaces.Box(-1.0, 1.0, shape=(control.pde.n_actuators,), dtype=np.float32)


class ParametricPDEEnv(gym.Env):
    """One controlled parametric PDE episode at a time (gymnasium ``Env``).

    Observation ``[m_1..m_Ns, mu / obs_scale]`` (float32); action ``a in [-1, 1]^Na`` (float32;
    the PDE receives ``action_scale * a``); reward ``-(c1 + alpha c2)`` with ``c1`` the mean
    squared state over all grid points at the start of the step and ``c2`` the mean squared
    physical amplitude. The time limit is a truncation; a blow-up (non-finite state or
    ``max|y| > pde.blowup_bound``) terminates with ``info["blowup"] = True`` and a reward of
    ``-(steps left) * pde.reward_bound()``.

    ``reset(seed=..., options={"mu": ...})`` fixes the parameter for one episode. Every ``info``
    carries ``state`` (a copy, ``(Nx,)``), ``state_cost``, ``action_cost``, ``mu``, ``t`` and
    ``blowup``.

    Args: see :func:`build_control` (``num_envs`` is 1).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}

    def __init__(
        self,
        pde: str | ParametricPDE = "ks",
        mu: float | Sequence[float] | None = None,
        sensor_noise: float = 0.0,
        solver: str | None = None,
        max_episode_steps: int | None = None,
        **pde_kwargs: Any,
    ):
        self.control = build_control(
            pde, 1, mu, sensor_noise, solver, max_episode_steps, **pde_kwargs
        )
        self.pde = self.control.pde
        self.observation_space = observation_space(self.control)
        self.action_space = action_space(self.control)
        self._needs_reset = True

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        override = check_options(options, ("mu",)).get("mu")
        obs, info = self.control.reset(np.array([0]), [self.np_random], [override])
        self._needs_reset = False
        return obs[0], _row(info, 0)

    def step(self, action):
        if self._needs_reset:
            raise RuntimeError("call reset() before step() (and after an episode ends)")
        a = self.control.validate_actions(action, self.action_space.shape)
        obs, reward, terminated, truncated, info = self.control.step(
            np.array([0]), a[None], [self.np_random]
        )
        self._needs_reset = bool(terminated[0] or truncated[0])
        return obs[0], float(reward[0]), bool(terminated[0]), bool(truncated[0]), _row(info, 0)


def check_options(options: dict[str, Any] | None, allowed: tuple[str, ...]) -> dict[str, Any]:
    """Validate reset ``options`` (``None`` or a dict with keys in ``allowed``)."""
    if options is None:
        return {}
    if not isinstance(options, dict):
        raise ValueError(f"options must be a dict; got {type(options).__name__}")
    unknown = set(options) - set(allowed)
    if unknown:
        raise ValueError(f"unknown reset options {sorted(unknown)}; allowed: {list(allowed)}")
    return options


def _row(info: dict[str, np.ndarray], i: int) -> dict[str, Any]:
    out = {key: value[i] for key, value in info.items()}
    for key in ("state_cost", "action_cost", "t"):
        out[key] = float(out[key])
    out["blowup"] = bool(out["blowup"])
    return out
