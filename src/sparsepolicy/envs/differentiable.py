"""The control step as a torch function of the state, the actions and the parameters.

:class:`DifferentiableControl` is the step of :class:`~sparsepolicy.envs.core.BatchedControl`
(the contract's costs and reward, the solver's sub-steps) written in torch from end to end, so a
trainer can take gradients of a rollout's return with respect to the actions, and through
them a policy's weights, the initial states and the parameters ``mu``. It goes around
gymnasium's numpy interface: no validation, clipping, sensor noise or episode bookkeeping, which
the trainer does. Its values are the env's (tested: the same states and rewards as
``env.step`` over whole episodes, to round-off where the env runs a compiled kernel, which
gives the same arithmetic in another order).

What is not differentiable, and need not be: the flux solvers' choice of sub-steps per row
(a function of ``max |y|``, piecewise constant) and the blow-up flag.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from sparsepolicy.envs.pde import ParametricPDE
from sparsepolicy.envs.solvers import Solver

__all__ = ["ControlState", "DifferentiableControl", "ParameterTerms", "StepResult"]


@dataclass(frozen=True)
class ControlState:
    """A batch of PDE states: spectral ``Y (B, n_modes)`` complex128 and physical
    ``y (B, n_points)`` float64, the same field."""

    Y: torch.Tensor
    y: torch.Tensor


@dataclass(frozen=True)
class ParameterTerms:
    """What the parameters ``mu (B, P)`` (physical units, float64) put into the dynamics and
    the observations: the observed parameters ``mu / obs_scale``, the linear symbol, the flux
    scale (or ``None``) and the parametric forcing ``(B, n_modes)``. Built once per rollout
    (:meth:`DifferentiableControl.terms`): the solver caches its coefficients by the symbol's
    identity."""

    mu: torch.Tensor
    observed: torch.Tensor
    L: torch.Tensor
    flux_scale: torch.Tensor | None
    forcing: torch.Tensor


@dataclass(frozen=True)
class StepResult:
    """One control step, per row ``(B,)``: the next state; the contract's costs on the state at
    the start of the step, ``state_cost = mean y^2`` and ``action_cost = mean (scale a)^2``,
    and the reward ``-(state_cost + alpha action_cost)``; and ``blowup`` (bool), where the new
    state left the PDE's ``blowup_bound`` (the env terminates those rows)."""

    state: ControlState
    reward: torch.Tensor
    state_cost: torch.Tensor
    action_cost: torch.Tensor
    blowup: torch.Tensor


class DifferentiableControl:
    """The batched control step of ``pde`` as a differentiable torch function.

    Args:
        pde: The PDE.
        solver: A solver bound to ``pde`` (an env's: ``env.control.solver``); its torch path
            is used (:meth:`~sparsepolicy.envs.solvers.Solver.differentiable`).
    """

    def __init__(self, pde: ParametricPDE, solver: Solver):
        self.pde = pde
        self.solver = solver.differentiable()
        self.device = self.solver.device
        actuators = torch.as_tensor(pde.actuators, dtype=torch.float64, device=self.device)
        self._actuators = actuators  # (Na, n_points)
        self._actuator_hat = pde.grid.forward(actuators)  # (Na, n_modes)
        self._sensors = torch.as_tensor(pde.sensor_indices, device=self.device)
        self._obs_scale = torch.as_tensor(
            pde.parameters.obs_scale, dtype=torch.float64, device=self.device
        )

    def terms(self, mu: torch.Tensor) -> ParameterTerms:
        """The parameter terms of ``mu (B, P)`` (float64, physical units; may require grad)."""
        pde, shape = self.pde, (mu.shape[0], self.pde.grid.n_modes)
        forcing = pde.parametric_forcing(mu)
        forcing = torch.zeros(shape, dtype=torch.complex128) if forcing is None else forcing
        flux_scale = pde.flux_scale(mu)
        return ParameterTerms(
            mu=mu,
            observed=mu.to(self.device) / self._obs_scale,
            L=pde.linear_symbol(mu).to(self.device),
            flux_scale=None if flux_scale is None else flux_scale.to(self.device),
            forcing=forcing.to(self.device).expand(shape),
        )

    def begin(self, env, seed: int, mu) -> tuple[ControlState, ParameterTerms]:
        """Reset ``env`` (the PDE's vector env, whose solver this is) with ``seed`` at the
        parameters ``mu (B, P)``; its states and parameter terms."""
        env.reset(seed=seed, options={"mu": mu})
        control = env.control
        return self.state(control.Y.clone()), self.terms(torch.as_tensor(control.mu))

    def state(self, Y: torch.Tensor) -> ControlState:
        """The state of spectra ``Y (B, n_modes)`` (an env's ``control.Y``)."""
        return ControlState(Y, self.solver.physical(Y))

    def observe(self, state: ControlState, terms: ParameterTerms) -> torch.Tensor:
        """Noise-free observations ``(B, n_sensors + P)`` float64: the sensor readings, then
        the observed parameters ``mu / obs_scale``, as the env returns them."""
        return torch.cat([state.y[:, self._sensors], terms.observed], dim=1)

    @staticmethod
    def restart(state: ControlState, live: torch.Tensor) -> ControlState:
        """The rows ``live (B,)`` of ``state``, the others zero (a blown-up row goes on from
        zero, out of the gradient)."""
        live = live[:, None]
        return ControlState(torch.where(live, state.Y, 0.0), torch.where(live, state.y, 0.0))

    @staticmethod
    def detach(state: ControlState) -> ControlState:
        return ControlState(state.Y.detach(), state.y.detach())

    def reward_bound(self) -> float:
        """The per-step charge of a blown-up row (:meth:`ParametricPDE.reward_bound`)."""
        return self.pde.reward_bound()

    def step(self, state: ControlState, action: torch.Tensor, terms: ParameterTerms) -> StepResult:
        """One control step of normalised actions ``(B, n_actuators)`` in ``[-1, 1]`` (not
        checked or clipped: a policy's ``tanh`` output)."""
        pde = self.pde
        amplitude = action.to(torch.float64) * pde.action_scale
        state_cost = state.y.square().mean(dim=1)
        action_cost = amplitude.square().mean(dim=1)
        multiplier = None
        forcing = terms.forcing
        if pde.actuation == "bilinear":
            # u y in the pointwise term s (flux(y) + w y): w = u / s (BatchedControl.step)
            u = amplitude @ self._actuators
            multiplier = u if terms.flux_scale is None else u / terms.flux_scale
        else:
            forcing = forcing + amplitude.to(torch.complex128) @ self._actuator_hat
        Y, y = self.solver.advance(
            state.Y,
            terms.L,
            forcing,
            pde.timeline.steps_per_action,
            terms.flux_scale,
            multiplier,
        )
        peak = y.detach().abs().amax(dim=1)
        blowup = ~torch.isfinite(peak) | (peak > pde.blowup_bound)
        reward = -(state_cost + pde.alpha * action_cost)
        return StepResult(ControlState(Y, y), reward, state_cost, action_cost, blowup)
