"""A natively batched gymnasium ``VectorEnv``: all sub-envs in one array computation."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from sparsepolicy.envs.env import action_space, build_control, check_options, observation_space
from sparsepolicy.envs.pde import ParametricPDE

__all__ = ["ParametricPDEVectorEnv"]


class ParametricPDEVectorEnv(VectorEnv):
    """``num_envs`` episodes of one PDE, stepped by ONE batched solver call per step.

    Sub-env ``i`` has its own parameter, initial condition and noise stream, drawn from its own
    generator: ``reset(seed=s)`` seeds sub-env ``i`` with ``s + i`` (as gymnasium's
    ``SyncVectorEnv`` does), so sub-env ``i`` reproduces ``ParametricPDEEnv`` reset with seed
    ``s + i`` exactly.

    Autoreset: ``"NextStep"`` (gymnasium's default: the step after an episode ends resets that
    sub-env and ignores its action), ``"SameStep"`` (the finished episode's last observation and
    info go to ``info["final_obs"]`` / ``info["final_info"]`` and the returned observation is the
    new episode's) or ``"Disabled"`` (call ``reset(options={"reset_mask": mask})``).

    ``reset(options=...)`` accepts ``"mu"`` (one parameter for all sub-envs, or one row per
    sub-env) and ``"reset_mask"`` (boolean ``(num_envs,)``: reset only these sub-envs).

    Args:
        pde, mu, sensor_noise, solver, max_episode_steps, **pde_kwargs: as
            :class:`ParametricPDEEnv`.
        device: Where the states are stepped (``build_control``); ``"cuda"`` for thousands of
            envs on a GPU.
        num_threads: Threads of the compiled KS kernel (default 1; 2 pays for hundreds of
            envs on otherwise idle cores).
        num_envs: Number of sub-environments.
        autoreset_mode: An :class:`gymnasium.vector.AutoresetMode` or its string value.
    """

    def __init__(
        self,
        num_envs: int,
        pde: str | ParametricPDE = "ks",
        mu: float | Sequence[float] | None = None,
        sensor_noise: float | Sequence[float] = 0.0,
        solver: str | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        max_episode_steps: int | None = None,
        num_threads: int = 1,
        device: str = "cpu",
        **pde_kwargs: Any,
    ):
        try:
            self.autoreset_mode = AutoresetMode(autoreset_mode)
        except ValueError as err:
            allowed = [m.value for m in AutoresetMode]
            raise ValueError(
                f"autoreset_mode must be one of {allowed}; got {autoreset_mode!r}"
            ) from err
        self.control = build_control(
            pde,
            num_envs,
            mu,
            sensor_noise,
            solver,
            max_episode_steps,
            num_threads,
            device,
            **pde_kwargs,
        )
        self.pde = self.control.pde
        self.num_envs = self.control.num_envs
        self.max_episode_steps = self.control.max_episode_steps
        self.obs_dim = self.control.obs_dim
        self.metadata = {"autoreset_mode": self.autoreset_mode}
        self.single_observation_space = observation_space(self.control)
        self.single_action_space = action_space(self.control)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._rngs = [seeding.np_random()[0] for _ in range(self.num_envs)]
        self._obs = np.zeros((self.num_envs, self.control.obs_dim), dtype=np.float32)
        self._pending_reset = np.zeros(self.num_envs, dtype=bool)
        self._started = np.zeros(self.num_envs, dtype=bool)

    def reset(
        self, *, seed: int | Sequence[int] | None = None, options: dict[str, Any] | None = None
    ):
        options = check_options(options, ("mu", "reset_mask"))
        mask = np.asarray(options.get("reset_mask", np.ones(self.num_envs, dtype=bool)))
        if mask.shape != (self.num_envs,) or mask.dtype != np.bool_:
            raise ValueError(
                f"options['reset_mask'] must be a bool array of shape ({self.num_envs},)"
            )
        rows = np.flatnonzero(mask)
        if seed is not None:
            seeds = (
                [seed + i for i in range(self.num_envs)] if isinstance(seed, int) else list(seed)
            )
            if len(seeds) != self.num_envs:
                raise ValueError(f"seed must be an int or {self.num_envs} ints; got {len(seeds)}")
            self._np_random, self._np_random_seed = seeding.np_random(seeds[0])
            for i in rows:
                self._rngs[i] = seeding.np_random(seeds[i])[0]
        mu = per_env_mu(options.get("mu"), self.pde.parameters.dim, self.num_envs)
        overrides = None if mu is None else [mu[i] for i in rows]
        obs, info = self.control.reset(rows, [self._rngs[i] for i in rows], overrides)
        self._obs[rows] = obs
        self._pending_reset[rows] = False
        self._started[rows] = True
        return self._obs.copy(), scatter_info(info, rows, self.num_envs)

    def step(self, actions):
        if not np.all(self._started):
            raise RuntimeError("call reset() before step()")
        actions = self.control.validate_actions(actions, self.action_space.shape)
        n = self.num_envs
        reward = np.zeros(n)
        terminated = np.zeros(n, dtype=bool)
        truncated = np.zeros(n, dtype=bool)
        resetting = np.flatnonzero(self._pending_reset)
        stepping = np.flatnonzero(~self._pending_reset)
        if self.autoreset_mode == AutoresetMode.DISABLED and resetting.size:
            raise RuntimeError("autoreset is disabled: reset finished sub-envs with reset_mask")
        infos: dict[str, np.ndarray] = {}
        if stepping.size:
            obs, r, term, trunc, info = self.control.step(
                stepping, actions[stepping], [self._rngs[i] for i in stepping]
            )
            self._obs[stepping] = obs
            reward[stepping], terminated[stepping], truncated[stepping] = r, term, trunc
            infos = scatter_info(info, stepping, n)
        if resetting.size:
            obs, info = self.control.reset(resetting, [self._rngs[i] for i in resetting])
            self._obs[resetting] = obs
            infos = merge_info(infos, scatter_info(info, resetting, n))
            self._pending_reset[resetting] = False
        done = terminated | truncated
        if self.autoreset_mode == AutoresetMode.SAME_STEP and done.any():
            rows = np.flatnonzero(done)
            final_obs, final_info = self._obs.copy(), infos
            obs, info = self.control.reset(rows, [self._rngs[i] for i in rows])
            self._obs[rows] = obs
            infos = merge_info(infos, scatter_info(info, rows, n))
            infos["final_obs"] = final_obs
            infos["final_info"] = final_info
            infos["_final_obs"] = infos["_final_info"] = done.copy()
        elif self.autoreset_mode == AutoresetMode.NEXT_STEP:
            self._pending_reset = done
        return self._obs.copy(), reward, terminated, truncated, infos


def per_env_mu(mu, p: int, n: int) -> list[np.ndarray] | None:
    """``options["mu"]`` of a vector reset as one ``(p,)`` row per sub-env: one parameter for
    all ``n`` sub-envs, or one row each; ``None`` stays ``None``.

    Raises:
        ValueError: Any other shape.
    """
    if mu is None:
        return None
    arr = np.asarray(mu, dtype=np.float64)
    if arr.ndim <= 1 and arr.size == p:
        return [arr.reshape(p)] * n
    if arr.shape == (n, p) or (p == 1 and arr.shape == (n,)):
        return list(arr.reshape(n, p))
    raise ValueError(
        f"options['mu'] must be one parameter of {p} value(s) or one row per sub-env "
        f"({n}, {p}); got shape {arr.shape}"
    )


def scatter_info(info: dict[str, np.ndarray], rows: np.ndarray, n: int) -> dict[str, np.ndarray]:
    """Per-row arrays -> arrays over all sub-envs, with gymnasium's ``_key`` presence masks."""
    out: dict[str, np.ndarray] = {}
    present = np.zeros(n, dtype=bool)
    present[rows] = True
    for key, value in info.items():
        full = np.zeros((n, *value.shape[1:]), dtype=value.dtype)
        full[rows] = value
        out[key] = full
        out[f"_{key}"] = present.copy()
    return out


def merge_info(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Combine two scattered infos over disjoint rows."""
    if not a:
        return b
    out = dict(a)
    for key, value in b.items():
        if key.startswith("_"):
            out[key] = a.get(key, np.zeros_like(value)) | value
        else:
            mask = b[f"_{key}"]
            merged = a[key].copy() if key in a else np.zeros_like(value)
            merged[mask] = value[mask]
            out[key] = merged
    return out
