"""The batched control task shared by the single and the vector environments.

:class:`BatchedControl` holds ``B`` independent episodes of one PDE as rows of a few arrays and
advances the rows it is given in one batched solver call. It knows the episode logic of the
contract (docs/contract.md: observations, costs, reward, truncation, blow-up) but nothing about
gymnasium; each row draws its randomness (parameter, initial condition, sensor noise) from the
generator it is handed, so row ``i`` of a vector env seeded ``s + i`` is the single env seeded
``s + i``, bit for bit.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from sparsepolicy.envs import kernels
from sparsepolicy.envs.cache import TRANSIENT_CACHE, TransientCache
from sparsepolicy.envs.errors import PDEBlowUp, PDEDefinitionError
from sparsepolicy.envs.pde import ParametricPDE
from sparsepolicy.envs.solvers import Solver, operator_rows

__all__ = ["ACTION_TOLERANCE", "BatchedControl"]

# Actions are float32 in [-1, 1]; allow the round-off of a float32 tanh or clip.
ACTION_TOLERANCE = 1e-6


class BatchedControl:
    """``num_envs`` episodes of one controlled PDE, stepped together.

    The states live on the solver's device (``solver.device``); what the env returns
    (observations, rewards, infos) is numpy on the host, as gymnasium wants it.

    Args:
        pde: The PDE.
        solver: A solver bound to ``pde``.
        num_envs: Number of rows ``B``.
        mu: A fixed parameter for every episode, or ``None`` to draw the training grid at reset.
        sensor_noise: Standard deviation of Gaussian noise on the sensor readings (not on ``mu``):
            one for every row, or one per row ``(num_envs,)`` (a batched evaluation of clean
            and noisy episodes; a row of std 0 draws no noise, as a clean env).
        max_episode_steps: Episode length in control steps (default: the PDE's time line; a
            shorter horizon is handy for quick experiments).
        cache: Transient cache (default: the process-wide one).
    """

    def __init__(
        self,
        pde: ParametricPDE,
        solver: Solver,
        num_envs: int,
        mu: float | Sequence[float] | None = None,
        sensor_noise: float | Sequence[float] = 0.0,
        max_episode_steps: int | None = None,
        cache: TransientCache = TRANSIENT_CACHE,
    ):
        if int(num_envs) != num_envs or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1; got {num_envs}")
        noise = np.asarray(sensor_noise, dtype=np.float64)
        if noise.shape not in ((), (num_envs,)):
            raise ValueError(
                f"sensor_noise must be one std or one per env ({num_envs},); got shape "
                f"{noise.shape}"
            )
        if not np.all(np.isfinite(noise)) or np.any(noise < 0):
            raise ValueError(f"sensor_noise must be a finite std >= 0; got {sensor_noise}")
        sensor_noise = float(noise) if noise.ndim == 0 else noise
        self.pde, self.solver, self.num_envs = pde, solver, int(num_envs)
        self.fixed_mu = None if mu is None else pde.parameters.validate(mu, "mu")
        self.sensor_noise = sensor_noise
        self._noise_std = np.broadcast_to(np.asarray(sensor_noise, np.float64), (self.num_envs,))
        horizon = pde.timeline.n_control_steps if max_episode_steps is None else max_episode_steps
        if int(horizon) != horizon or horizon < 1:
            raise ValueError(f"max_episode_steps must be an integer >= 1; got {max_episode_steps}")
        self.max_episode_steps = int(horizon)
        self.cache = cache
        self.obs_dim = pde.n_sensors + pde.parameters.dim
        grid, B = pde.grid, self.num_envs
        self._actuators = np.ascontiguousarray(pde.actuators, dtype=np.float64)
        self._actuator_hat = grid.forward(torch.from_numpy(self._actuators)).numpy()
        self.device = solver.device
        self.Y = torch.zeros(B, grid.n_modes, dtype=torch.complex128, device=self.device)
        self.y = torch.zeros(B, grid.n_points, dtype=torch.float64, device=self.device)
        self.mu = np.tile(np.array(pde.parameters.low, dtype=np.float64), (B, 1))
        self.steps = np.zeros(B, dtype=np.int64)
        self._refresh_parameter_terms()

    # ----------------------------------------------------------------------------- parameters
    def _refresh_parameter_terms(self) -> None:
        # New tensors, never in-place updates: solvers cache coefficients by tensor identity.
        mu = torch.as_tensor(self.mu)
        self.L = self._on_device(self.pde.linear_symbol(mu))
        self.flux_scale = self._on_device(self.pde.flux_scale(mu))
        forcing = self.pde.parametric_forcing(mu)
        shape = (self.num_envs, self.pde.grid.n_modes)
        self._parametric = (
            np.broadcast_to(forcing.numpy(), shape).copy()
            if forcing is not None
            else np.zeros(shape, dtype=np.complex128)
        )

    def _on_device(self, tensor: torch.Tensor | None) -> torch.Tensor | None:
        """``tensor`` (a PDE method's output, built on the CPU) on the states' device."""
        return None if tensor is None else tensor.to(self.device)

    def choose_mu(self, rng: np.random.Generator, override=None) -> np.ndarray:
        """The parameter of a new episode: ``override``, else the fixed one, else a grid draw."""
        if override is not None:
            return self.pde.parameters.validate(override, "options['mu']")
        if self.fixed_mu is not None:
            return self.fixed_mu
        return self.pde.parameters.sample_train(rng)

    # ---------------------------------------------------------------------------------- reset
    def _transients(self, mu: np.ndarray, y0: np.ndarray) -> torch.Tensor:
        """Spectral states at the end of the uncontrolled transient, ``(n, n_modes)``."""
        keys = [
            (self.pde.name, self.solver.cache_key, m.tobytes(), y.tobytes())
            for m, y in zip(mu, y0, strict=True)
        ]
        out = [self.cache.get(key) for key in keys]
        missing = [i for i, state in enumerate(out) if state is None]
        if missing:
            mu_t = torch.as_tensor(mu[missing])
            forcing = self._on_device(self.pde.parametric_forcing(mu_t))
            Y0 = self.pde.grid.forward(torch.as_tensor(y0[missing], device=self.device))
            if forcing is None:
                forcing = torch.zeros_like(Y0)
            Y, _ = self.solver.advance(
                Y0,
                self._on_device(self.pde.linear_symbol(mu_t)),
                forcing,
                self.pde.timeline.warmup_steps,
                self._on_device(self.pde.flux_scale(mu_t)),
            )
            for j, i in enumerate(missing):
                out[i] = Y[j].cpu().clone()  # the cache is host memory, shared by devices
                self.cache.put(keys[i], out[i])
        return torch.stack(out).to(self.device)

    def _initial_condition(self, rng: np.random.Generator) -> np.ndarray:
        """The PDE's initial condition, checked: ``(n_points,)`` finite floats.

        Raises:
            PDEDefinitionError: Another shape, or NaN or inf values.
        """
        pde, nx = self.pde, self.pde.grid.n_points
        y0 = np.asarray(pde.initial_condition(rng), np.float64)
        if y0.shape != (nx,):
            raise PDEDefinitionError(
                f"{type(pde).__name__}.initial_condition must return shape ({nx},) (the grid's "
                f"n_points); got {y0.shape}"
            )
        if not np.all(np.isfinite(y0)):
            raise PDEDefinitionError(
                f"{type(pde).__name__}.initial_condition returned {int((~np.isfinite(y0)).sum())} "
                f"NaN or inf values of {nx}"
            )
        return y0

    def _refuse_warmup_blowup(self, mu: np.ndarray, y: torch.Tensor) -> None:
        """Raise if a state leaves the blow-up bound in the uncontrolled warm-up: the PDE's
        blow-up, before any action could cause or prevent it.

        Raises:
            PDEBlowUp: Naming the parameter, the warm-up's steps and the bound.
        """
        peak = y.abs().amax(dim=1).cpu().numpy()
        bad = ~np.isfinite(peak) | (peak > self.pde.blowup_bound)
        if bad.any():
            i, timeline = int(np.flatnonzero(bad)[0]), self.pde.timeline
            raise PDEBlowUp(
                f"{type(self.pde).__name__} blows up before control starts: at mu="
                f"{mu[i].tolist()}, max |y| = {peak[i]:.4g} > blowup_bound = "
                f"{self.pde.blowup_bound:g} after the {timeline.warmup_steps} uncontrolled "
                f"warm-up steps (t = {timeline.control_start:g}); check its linear_symbol, "
                "forcing and initial condition"
            )

    def reset(
        self, rows: np.ndarray, rngs: Sequence[np.random.Generator], overrides=None
    ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Start new episodes in ``rows``; ``rngs[j]`` is row ``rows[j]``'s generator.

        Args:
            rows: Row indices ``(n,)``.
            rngs: One generator per row in ``rows``.
            overrides: ``None`` or one parameter (or ``None``) per row in ``rows``.

        Returns:
            Observations ``(n, obs_dim)`` float32 and an info dict of per-row arrays.
        """
        rows = np.asarray(rows, dtype=np.int64)
        overrides = [None] * len(rows) if overrides is None else overrides
        mu = np.stack([self.choose_mu(r, o) for r, o in zip(rngs, overrides, strict=True)])
        y0 = np.stack([self._initial_condition(r) for r in rngs])
        Y = self._transients(mu, y0)
        y_start = self.solver.physical(Y)
        self._refuse_warmup_blowup(mu, y_start)
        idx = torch.as_tensor(rows, device=self.device)
        self.Y = self.Y.index_copy(0, idx, Y)
        self.y = self.y.index_copy(0, idx, y_start)
        self.mu = self.mu.copy()
        self.mu[rows] = mu
        self.steps[rows] = 0
        self._refresh_parameter_terms()
        y = self.y[idx].cpu().numpy()
        info = self._info(rows, y, np.mean(y * y, axis=1), np.zeros(len(rows)))
        return self._observe(rows, y, rngs), info

    # ----------------------------------------------------------------------------------- step
    def validate_actions(self, actions, expected: tuple[int, ...]) -> np.ndarray:
        """Check normalised actions of shape ``expected`` and return them as float64.

        Raises:
            ValueError: complex or non-numeric, wrong shape, non-finite entries, or entries
                outside ``[-1, 1]``.
        """
        raw = np.asarray(actions)
        if np.iscomplexobj(raw):  # numpy would drop the imaginary part with only a warning
            raise ValueError(f"action must be real; got complex entries of dtype {raw.dtype}")
        try:
            a = np.asarray(raw, dtype=np.float64)
        except (TypeError, ValueError) as err:
            raise ValueError(f"action must be a numeric array of shape {expected}") from err
        if a.shape != expected:
            raise ValueError(f"action must have shape {expected}; got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError("action must be finite; got NaN or inf")
        worst = float(np.max(np.abs(a))) if a.size else 0.0
        if worst > 1.0 + ACTION_TOLERANCE:
            raise ValueError(
                f"action must lie in [-1, 1] (the action space; physical amplitude = "
                f"{self.pde.action_scale:g} * action); got max |action| = {worst:.4g}"
            )
        return np.clip(a, -1.0, 1.0)

    def step(
        self, rows: np.ndarray, actions: np.ndarray, rngs: Sequence[np.random.Generator]
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
        """Apply validated actions ``(n, Na)`` to ``rows`` for one control step.

        Returns:
            ``(obs, reward, terminated, truncated, info)`` for the rows, in row order.
        """
        rows = np.asarray(rows, dtype=np.int64)
        pde, timeline = self.pde, self.pde.timeline
        everything = len(rows) == self.num_envs
        idx = torch.as_tensor(rows, device=self.device)
        Y, y, parametric = (
            (self.Y, self.y, self._parametric)
            if everything
            else (self.Y[idx], self.y[idx], self._parametric[rows])
        )
        L, flux_scale = (
            t if everything else operator_rows(t, idx) for t in (self.L, self.flux_scale)
        )
        amplitude = actions * pde.action_scale
        # Costs on the state at the start of the control step (SPEC section 1). numpy row
        # reductions keep every row independent of the batch.
        y_start = y.cpu().numpy()
        state_cost = np.mean(y_start * y_start, axis=1)
        action_cost = np.mean(amplitude**2, axis=1)
        if pde.actuation == "bilinear":
            # u y in the pointwise term s (flux(y) + w y): w = u / s
            u = kernels.actuation_sum(amplitude, self._actuators)
            w = u if flux_scale is None else u / flux_scale.cpu().numpy()
            multiplier = torch.from_numpy(w).to(self.device)
            forcing = torch.from_numpy(parametric).to(self.device)
        else:
            multiplier = None
            forcing = torch.from_numpy(
                parametric + kernels.actuation_sum(amplitude, self._actuator_hat)
            ).to(self.device)
        Y, y = self.solver.advance(Y, L, forcing, timeline.steps_per_action, flux_scale, multiplier)
        if everything:
            self.Y, self.y = Y, y
        else:
            self.Y = self.Y.index_copy(0, idx, Y)
            self.y = self.y.index_copy(0, idx, y)
        remaining = self.max_episode_steps - self.steps[rows]
        self.steps[rows] += 1
        y_np = y.cpu().numpy()
        peak = np.max(np.abs(y_np), axis=1)
        blowup = ~np.isfinite(peak) | (peak > pde.blowup_bound)
        reward = -(state_cost + pde.alpha * action_cost)
        # A blow-up costs the worst non-blown-up step for every step left: never pays to end early.
        reward = np.where(blowup, -remaining * pde.reward_bound(), reward)
        truncated = (self.steps[rows] >= self.max_episode_steps) & ~blowup
        info = self._info(rows, y_np, state_cost, action_cost)
        info["blowup"] = blowup
        return self._observe(rows, y_np, rngs), reward, blowup, truncated, info

    # ---------------------------------------------------------------------------- observation
    def _observe(self, rows, y: np.ndarray, rngs) -> np.ndarray:
        sensors = y[:, self.pde.sensor_indices]
        std = self._noise_std[rows]
        noisy = np.flatnonzero(std > 0)
        if noisy.size:  # sensors is a copy (fancy indexing); clean rows are left untouched
            n = self.pde.n_sensors
            sensors[noisy] += np.stack([rngs[j].normal(0.0, std[j], n) for j in noisy])
        obs = np.concatenate([sensors, self.pde.parameters.observe(self.mu[rows])], axis=1)
        # A blowing-up state reads as 0 where float32 cannot hold it (NaN, inf, or finite
        # beyond its range, which the cast would turn into inf): observations, and so the
        # replay buffer and the critics' inputs, stay finite (0 * inf would be NaN in a target).
        representable = np.abs(obs) <= np.finfo(np.float32).max
        return np.where(representable, obs, 0.0).astype(np.float32)

    def _info(self, rows, y: np.ndarray, state_cost, action_cost) -> dict[str, np.ndarray]:
        timeline = self.pde.timeline
        return {
            "state": y.copy(),
            "state_cost": np.asarray(state_cost, dtype=np.float64),
            "action_cost": np.asarray(action_cost, dtype=np.float64),
            "mu": self.mu[rows].copy(),
            "t": timeline.control_start + self.steps[rows] * timeline.control_dt,
            "blowup": np.zeros(len(rows), dtype=bool),
        }
