"""Field models: a PDE of the product identified from its states, in its own terms.

From recorded episodes of a 1-D or 2-D PDE (states ``y_n`` at the control steps, the actions
held between them, the parameters), fit the coefficients of :func:`~sparsepolicy.envs.field_library`
terms and the actuation gain, sparse, by thresholded least squares, on the integral form of
one control step in Fourier space::

    Y_{n+1} - Y_n = dt / 2 (Theta(y_n) + Theta(y_{n+1})) xi + dt F[u_n] gain,

(the trapezoid rule for the state's terms; the action is held over the step, so its integral is
exact). The trapezoid rule is accurate on the modes the control step resolves, those with
``|l(k) dt| <= stiffness`` for the model's own linear symbol ``l``: KS's stiff high modes
(``k^4`` at ``k = 9``) would bias every coefficient, and so would a mode the step moves by
more than ``stiffness`` of its size in the data, whatever moves it (an advection the symbol
does not hold). So the fit starts on the modes of the four lowest wavenumbers ``|k|``, reads
the symbol it found, refits on the modes that symbol resolves, and repeats until the set of
modes is stable. Each mode's rows are divided by its RMS amplitude, so a mode that holds
most of the energy (CDR's mean, growing) does not hide the terms that act elsewhere (its
diffusion). A term is kept when its RMS contribution ``|xi_f| rms(Theta_f)`` is at least
``tolerance`` of the target's standard deviation (the regressor's rule:
:func:`~sparsepolicy.policies.regression.thresholded_least_squares`).

A linear PDE is fitted exactly first. Each Fourier mode of a linear PDE with constant
coefficients moves on its own over a control step, ``Y_{n+1} = m Y_n + q (gain U_n + F)``,
with the multiplier ``m = exp(l(k, mu) Dt)``, whatever the step resolves; so a complex least
squares per episode (one ``mu``) and mode gives ``m``, its logarithm the symbol ``l`` (the
phase unwrapped along the modes: advection turns CDR's modes by up to 0.75 rad per step,
too far for the trapezoid rule), and thresholded least squares of the symbols on the
library's linear terms gives the PDE. ``q`` is the solver's response to the actuation held
over the step: ``(m - 1) / l`` for a rate, ``(m - 1) / (m^(1/s) - 1)`` for an increment per
solver step (``s`` per control step, as the template says). Each mode's constant, per unit
of that response, is the forcing, fitted on the library's forcing terms and kept where it
halves the residual. Where that linear model does not explain the data (a nonlinear PDE: KS),
the trapezoid fit runs; on 2-D it runs alone (the phases unwrap along a line of modes).

Where the trapezoid fit leaves the step unexplained, the step may be too long for the rule
even on the slow modes: Kolmogorov flow's laminar flow turns a mode of ``|k| = 4`` by a radian
per control step, and every coefficient comes out 13% high. Then the kept terms'
coefficients are refined by Gauss-Newton on the model's own control step (its solver, the
step every trainer takes), from the trapezoid fit's, terms that fall below the regressor's
rule are dropped once, and the fit's residual is the refined model's one-step error (on the
refinement's transitions, spread over the data).

The model steps on the fewest solver sub-steps per solver step its sub-step control accepts
on every state of the data, or where none does, on the count that takes the fewest over them,
refinements counted (:func:`own_substeps`): fitted on the control step, it holds no finer
scale.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from sparsepolicy.envs import DifferentiableControl, ParametricPDE
from sparsepolicy.envs.identified import (
    Fields,
    IdentifiedPDE,
    derivative_symbol,
    field_library,
    forcing_mode,
    spectra,
)
from sparsepolicy.envs.solvers import make_solver
from sparsepolicy.policies.regression import contribution_floor, thresholded_least_squares

__all__ = ["FieldData", "FieldFit", "identify_field_model", "own_substeps"]

#: Fit modes to start from: the lowest four with energy.
FIRST_MODES = 4

#: Transitions a refinement of the coefficients through the model's step is fitted on.
REFINE_TRANSITIONS = 128

#: Iterations of that refinement at most.
REFINE_ITERATIONS = 6

#: Refits of the mode set at most (KS and CDR settle after one).
MODE_ROUNDS = 6

#: The smallest one-step multiplier a linear fit reads a mode's symbol from (a decay of
#: ``exp(-4.6)`` per control step).
MEASURABLE = 1e-2


@dataclass(frozen=True)
class FieldData:
    """Transitions of a PDE at its control steps.

    Attributes:
        states: ``y_n``, ``(N, Nx)``.
        next_states: ``y_{n+1}``, ``(N, Nx)``.
        actions: The actions held from ``n`` to ``n + 1``, ``(N, Na)``, in ``[-1, 1]``.
        mu: The parameters of each transition's episode, ``(N, P)``.
    """

    states: np.ndarray
    next_states: np.ndarray
    actions: np.ndarray
    mu: np.ndarray

    @classmethod
    def from_episodes(cls, states: np.ndarray, actions: np.ndarray, mu: np.ndarray) -> FieldData:
        """From recorded episodes: ``states (T + 1, n, Nx)``, ``actions (T, n, Na)``,
        ``mu (n, P)`` (:func:`sparsepolicy.experiments.rollout.run_episodes` with ``record``);
        steps after an episode's blow-up are the caller's to cut."""
        t, n = actions.shape[:2]
        return cls(
            states=states[:-1].reshape(t * n, -1),
            next_states=states[1:].reshape(t * n, -1),
            actions=actions.reshape(t * n, -1),
            mu=np.broadcast_to(mu[None], (t, *mu.shape)).reshape(t * n, -1),
        )

    def __len__(self) -> int:
        return self.states.shape[0]


@dataclass(frozen=True)
class FieldFit:
    """An identified field model and how well it explains its data.

    Attributes:
        pde: The model, a PDE of the product.
        modes: Fourier modes the last fit used (``|l(k) dt| <= stiffness``).
        residual: Relative RMS residual of the fit on those modes (weighted as fitted).
        explained: Whether ``residual <= unexplained_level``: above it, the data hold a term
            the library lacks (or the model cannot be trusted), and the fit says so.
        unexplained_level: The level ``residual`` was judged against.
        contributions: ``{term: share}`` of each kept term's contribution, the largest 1.
        linear: Whether the exact linear fit explained the data (else the trapezoid fit
            ran; ``modes`` are the modes each read).
        refined: Whether the trapezoid fit's coefficients were refined through the model's
            own control step (where the trapezoid rule left the step unexplained); then
            ``residual`` is the refined model's one-step error (:func:`step_error`).
    """

    pde: IdentifiedPDE
    modes: np.ndarray
    residual: float
    explained: bool
    unexplained_level: float
    contributions: dict[str, float]
    linear: bool = False
    refined: bool = False

    def equation(self, precision: int = 4) -> str:
        """``y_t = ...`` with every kept term and the actuation ``u``, largest contribution
        first."""
        order = sorted(self.contributions, key=self.contributions.get, reverse=True)
        parts = []
        for name in order:
            c = self.pde.gain if name == "u" else self.pde.coefficients[name]
            sign = ("-" if c < 0 else "") if not parts else ("- " if c < 0 else "+ ")
            parts.append(f"{sign}{abs(c):.{precision}g} {name}")
        return "y_t = " + " ".join(parts)


def stepper(pde: ParametricPDE) -> Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]:
    """``step(states, actions, mu)``: the states one control step after ``states (N,
    n_points)`` under ``actions (N, Na)`` at ``mu (N, P)``, by ``pde``'s own solver (a
    model's: the step every trainer takes), its solver built once."""
    control = DifferentiableControl(pde, make_solver(pde.default_solver, pde, pde.solvers))

    def step(states: np.ndarray, actions: np.ndarray, mu: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            terms = control.terms(torch.as_tensor(mu, dtype=torch.float64))
            state = control.state(pde.grid.forward(torch.as_tensor(states)))
            return control.step(state, torch.as_tensor(actions), terms).state.y.numpy()

    return step


def step_error(predicted: np.ndarray, states: np.ndarray, next_states: np.ndarray) -> float:
    """A model's one-step error, ``||predicted - next_states|| / ||next_states - states||``
    (0: exact; 1: no better than standing still; ``inf`` where the model blew up)."""
    if not np.all(np.isfinite(predicted)):
        return float("inf")  # the model blows up: a term the data did not pin down
    return float(np.linalg.norm(predicted - next_states) / np.linalg.norm(next_states - states))


def _design(template: ParametricPDE, data: FieldData, terms, modes: np.ndarray):
    """The regression's rows on ``modes``: real and imaginary parts of every transition's
    integral form, each mode's rows divided by its RMS amplitude. Columns: the terms, then
    the actuation. A transition's next state is the next transition's state within an
    episode, so each distinct state (at its parameter) is computed once."""
    grid, dt = template.grid, template.timeline.control_dt
    both = np.concatenate([data.states, data.next_states])
    mu = np.concatenate([data.mu, data.mu])
    _, first, inverse = np.unique(
        np.concatenate([both, mu], axis=1), axis=0, return_index=True, return_inverse=True
    )
    before, after = (torch.as_tensor(i) for i in np.split(inverse.reshape(-1), 2))
    y, mu = torch.as_tensor(both[first]), torch.as_tensor(mu[first])
    Y = spectra(grid, y)
    fields = Fields(grid, Y, y)  # the derivatives once
    index = torch.as_tensor(modes)
    Y0, Y1 = Y[before][:, index].numpy(), Y[after][:, index].numpy()
    weight = 1.0 / np.sqrt(np.mean(np.abs(Y0) ** 2, axis=0))
    columns = []
    for term in terms:
        value = term.spectrum(grid, Y, y, mu, fields)[:, index]
        columns.append(0.5 * dt * (value[before] + value[after]).numpy() * weight)
    u = (template.action_scale * data.actions) @ np.asarray(template.actuators)
    columns.append(dt * spectra(grid, u)[:, index].numpy() * weight)
    X = np.stack([c.ravel() for c in columns], axis=1)
    b = ((Y1 - Y0) * weight).ravel()
    return np.concatenate([X.real, X.imag]), np.concatenate([b.real, b.imag])


def _resolved_modes(template, coefficients, terms, mu, energetic, stiffness) -> np.ndarray:
    """The energetic modes whose fitted linear symbol at the data's mean ``mu`` is resolved
    by the control step: ``|l(k) dt| <= stiffness``."""
    symbol = np.zeros(template.grid.n_modes, np.complex128)
    for term, c in zip(terms, coefficients, strict=False):
        if term.kind == "linear" and c != 0:
            factor = float(np.squeeze(term.factor(mu[None, :])))
            symbol += c * factor * derivative_symbol(template.grid, term.operator)
    resolved = np.abs(symbol) * template.timeline.control_dt <= stiffness
    # the Nyquist modes: their symbol is the model's convention, not data
    return np.flatnonzero(resolved & energetic & ~nyquist_modes(template.grid))


def nyquist_modes(grid) -> np.ndarray:
    """Which of the grid's spectral modes are Nyquist modes, ``(n_modes,)`` bool (1-D: the
    last; 2-D: the last column along ``x`` and the middle row along ``y``)."""
    if grid.ndim == 1:
        return np.arange(grid.n_modes) == grid.n_modes - 1
    columns = np.arange(grid.nx // 2 + 1) == grid.nx // 2
    rows = np.arange(grid.ny) == grid.ny // 2
    return (rows[:, None] | columns[None, :]).ravel()


def _lowest_modes(grid, energetic: np.ndarray) -> np.ndarray:
    """The energetic modes of the :data:`FIRST_MODES` smallest wavenumbers ``|k|`` (on 2-D
    all the modes of each: the isotropic operators are told apart by ``|k|`` alone)."""
    size = np.round(np.abs(derivative_symbol(grid, "y_xx" if grid.ndim == 1 else "lap y")), 9)
    chosen = energetic & ~nyquist_modes(grid)
    smallest = np.unique(size[chosen])[:FIRST_MODES]
    return np.flatnonzero(chosen & np.isin(size, smallest))


def _episodes(mu: np.ndarray) -> np.ndarray:
    """Each transition's episode, as an index of the distinct parameter rows."""
    return np.unique(mu, axis=0, return_inverse=True)[1].reshape(-1)


def _linear_fit(template: ParametricPDE, data: FieldData, terms, energetic, tolerance):
    """The linear model of the module docstring: ``(coefficients, modes, residual)``, the
    coefficients over ``terms`` then the gain, the residual relative to the step's change
    (``inf`` where it cannot be fitted)."""
    grid, dt = template.grid, template.timeline.control_dt
    sub_steps = template.timeline.steps_per_action
    increment = template.forcing_is_increment
    Y0 = np.fft.rfft(data.states, axis=1)
    Y1 = np.fft.rfft(data.next_states, axis=1)
    U = np.fft.rfft((template.action_scale * data.actions) @ np.asarray(template.actuators), axis=1)
    modes = np.flatnonzero(energetic)
    if grid.n_points % 2 == 0:
        modes = modes[modes != grid.n_modes - 1]  # the Nyquist mode: no odd derivative acts
    episodes = _episodes(data.mu)
    n_episodes = episodes.max() + 1
    multiplier = np.ones((n_episodes, len(modes)), np.complex128)
    actuation = np.zeros_like(multiplier)
    constant = np.zeros_like(multiplier)
    amplitude = np.zeros(multiplier.shape)
    actuated = np.zeros(multiplier.shape, bool)
    for e in range(n_episodes):
        rows = episodes == e
        amplitude[e] = np.sqrt(np.mean(np.abs(Y0[rows][:, modes]) ** 2, axis=0))
        actuated[e] = np.abs(U[rows][:, modes]).max(axis=0) > 0
        for j, k in enumerate(modes):
            A = np.stack([Y0[rows, k], U[rows, k], np.ones(rows.sum())], axis=1)
            multiplier[e, j], actuation[e, j], constant[e, j] = np.linalg.lstsq(
                A, Y1[rows, k], rcond=None
            )[0]
    # the modes from the lowest up to the first a step damps below MEASURABLE in any episode:
    # past it a mode holds the actuation's last push, not its own multiplier
    damped = np.flatnonzero(np.any(np.abs(multiplier) < MEASURABLE, axis=0))
    keep = slice(0, damped[0] if len(damped) else len(modes))
    modes, multiplier = modes[keep], multiplier[:, keep]
    actuation, constant = actuation[:, keep], constant[:, keep]
    amplitude, actuated = amplitude[:, keep], actuated[:, keep]
    # a mode at rounding level in an episode says nothing of its multiplier there
    heard = amplitude > 1e-7 * amplitude.max(axis=1, keepdims=True)
    if len(modes) < FIRST_MODES:
        return None, modes, np.inf
    phase = np.unwrap(np.angle(multiplier), axis=1)  # along the modes, from the lowest
    symbol = (np.log(np.abs(multiplier)) + 1j * phase) / dt
    q = _held_response(symbol, dt, sub_steps, increment)
    mu = np.stack([data.mu[episodes == e][0] for e in range(n_episodes)])

    def columns(kind: str, shape) -> tuple[list, np.ndarray]:
        """The ``kind`` terms and their values ``(episode, mode, term)`` on the modes."""
        chosen = [t for t in terms if t.kind == kind]
        values = [
            np.broadcast_to(
                t.factor(mu) * shape(t)[modes][None, :],
                multiplier.shape,
            )
            for t in chosen
        ]
        return chosen, np.stack(values, axis=-1)

    def regress(features: np.ndarray, target: np.ndarray, scale: np.ndarray) -> np.ndarray:
        X = (features * scale[..., None]).reshape(-1, features.shape[-1])
        b = (target * scale).ravel()
        return thresholded_least_squares(
            np.concatenate([X.real, X.imag]), np.concatenate([b.real, b.imag]), tolerance
        )

    linear, features = columns("linear", lambda t: derivative_symbol(grid, t.operator))
    scale = heard / np.maximum(np.abs(symbol), 1e-12 + 1e-6 * np.abs(symbol).max())
    xi = regress(features, symbol, scale)
    pushed = actuated & heard  # the episodes and modes the actuation reached
    qa = q[pushed]
    gain = float(np.real(np.vdot(qa, actuation[pushed])) / np.vdot(qa, qa).real)
    # the fitted linear model's own step, from every transition's state
    model_symbol = np.einsum("emt,t->em", features, xi)
    m = np.exp(model_symbol * dt)
    response = _held_response(model_symbol, dt, sub_steps, increment)
    predicted = m[episodes] * Y0[:, modes] + response[episodes] * gain * U[:, modes]
    weight = 1.0 / np.sqrt(np.mean(np.abs(Y0[:, modes]) ** 2, axis=0))
    change = np.linalg.norm((Y1[:, modes] - Y0[:, modes]) * weight)

    def residual_of(prediction: np.ndarray) -> float:
        return float(np.linalg.norm((prediction - Y1[:, modes]) * weight) / change)

    residual = residual_of(predicted)
    # a forcing is kept where it explains the step: the per-mode constants, per unit of the
    # held response, on the library's forcing terms; kept if it halves the residual
    forcing, shapes = columns("forcing", lambda t: forcing_mode(grid, t.mode, t.trig))
    zeta = regress(shapes, constant / q, heard * weight[None, :])
    forced = predicted + response[episodes] * np.einsum("emt,t->em", shapes, zeta)[episodes]
    if residual_of(forced) < 0.5 * residual:
        residual = residual_of(forced)
    else:
        zeta = np.zeros_like(zeta)
    coefficients = np.zeros(len(terms) + 1)
    index = {t.name: i for i, t in enumerate(terms)}
    for t, c in zip(linear + forcing, np.concatenate([xi, zeta]), strict=True):
        coefficients[index[t.name]] = c
    coefficients[-1] = gain
    return coefficients, modes, residual


def _held_response(symbol: np.ndarray, dt: float, sub_steps: int, increment: bool) -> np.ndarray:
    """The solver's response over one control step ``dt`` to what is held over it, per unit:
    ``(m - 1) / l`` for a rate, ``(m - 1) / (m^(1/s) - 1)`` for an increment per solver step
    (``m = exp(l dt)``; the limits ``dt`` and ``s`` where ``l dt`` vanishes)."""
    m = np.exp(symbol * dt)
    small = np.abs(symbol) * dt < 1e-12
    safe = np.where(small, 1.0, symbol)
    if increment:
        per_step = np.exp(safe * dt / sub_steps) - 1
        return np.where(small, sub_steps, (m - 1) / per_step)
    return np.where(small, dt, (m - 1) / safe)


def identify_field_model(
    template: ParametricPDE,
    data: FieldData,
    *,
    tolerance: float = 0.01,
    stiffness: float = 0.5,
    forcing_modes: int = 4,
    unexplained_level: float = 0.05,
    substeps: int | str = "auto",
) -> FieldFit:
    """Fit a field model of ``template``'s dynamics to ``data`` (see the module docstring).

    Args:
        template: The PDE whose setting (grid, time line, actuators, parameters) the data
            come from; its dynamics are not read.
        data: Transitions at the control steps.
        tolerance: Smallest RMS contribution of a kept term, relative to the target's std.
        stiffness: Largest ``|l(k) dt|`` of a fitted mode.
        forcing_modes: The library's highest forcing wavenumber index.
        unexplained_level: Largest relative residual of an explained fit.
        substeps: The model's flux-solver sub-steps per solver step, or ``"auto"``: at most
            its solver's own, the fewest the sub-step control accepts on every state of the
            data, else the count that takes the fewest over them (:func:`own_substeps`). The
            refinement fits the model's step on them.

    Raises:
        ValueError: Too few transitions for the library, or data of another grid.
    """
    grid = template.grid
    terms = field_library(grid, template.parameters, forcing_modes)
    if data.states.shape[1] != template.grid.n_points:
        raise ValueError(
            f"data states have {data.states.shape[1]} points; the template's grid has "
            f"{template.grid.n_points}"
        )
    if len(data) < len(terms) + 1:
        raise ValueError(f"{len(data)} transitions cannot fit {len(terms) + 1} terms")
    Y0, Y1 = (spectra(grid, y).numpy() for y in (data.states, data.next_states))
    amplitude = np.sqrt(np.mean(np.abs(Y0) ** 2, axis=0))
    energetic = amplitude > 1e-9 * amplitude.max()
    # a mode the step moves by more than `stiffness` of its size is not resolved in time,
    # whatever carries it: an advection the linear symbol does not hold (Kolmogorov's)
    change = np.sqrt(np.mean(np.abs(Y1 - Y0) ** 2, axis=0))
    slow = change <= stiffness * np.maximum(amplitude, 1e-300)
    # the phase unwrapping of the exact linear fit needs the modes on one line: 1-D
    coefficients, modes, residual = (
        _linear_fit(template, data, terms, energetic, tolerance)
        if grid.ndim == 1
        else (None, None, np.inf)
    )
    # a mean the data never moved (mean-zero actuators, no source of it) the model holds too
    means = np.abs(data.next_states.mean(axis=1) - data.states.mean(axis=1))
    setting = dict(
        substeps=None if substeps == "auto" else substeps,
        forcing_modes=forcing_modes,
        conserves_mean=bool(means.max() <= 1e-9 * np.abs(data.states).max()),
    )
    if residual <= unexplained_level:
        X, _ = _design(template, data, terms, modes)  # each term's size in one step
        # the exact solver of a linear model takes no sub-steps
        pde = _pde(template, terms, coefficients, linear=True, **{**setting, "substeps": None})
        shares = _shares(terms, coefficients, X)
        return FieldFit(pde, modes, residual, True, unexplained_level, shares, linear=True)
    modes = _lowest_modes(grid, energetic & slow)
    mean_mu = data.mu.mean(axis=0)
    for _ in range(MODE_ROUNDS):
        X, b = _design(template, data, terms, modes)
        coefficients = thresholded_least_squares(X, b, tolerance)
        resolved = _resolved_modes(
            template, coefficients, terms, mean_mu, energetic & slow, stiffness
        )
        if len(resolved) < FIRST_MODES or np.array_equal(resolved, modes):
            break
        modes = resolved
    residual = float(np.linalg.norm(X @ coefficients - b) / np.linalg.norm(b))
    if substeps == "auto":  # from the trapezoid fit's speeds, before a refinement steps it
        setting["substeps"] = own_substeps(
            _pde(template, terms, coefficients, linear=False, **setting), data
        )
    refined = False
    if residual > unexplained_level:  # the step may be too long for the trapezoid rule
        candidate, jacobian, error = _refine(template, terms, coefficients, data, setting)
        # the terms the trapezoid rule's bias kept, by the regressor's own rule, once
        rms, floor = contribution_floor(X, b, tolerance)
        small = (candidate != 0) & (np.abs(candidate) * rms[:, 0] < floor[0])
        small[-1] = False  # the gain
        if small.any():
            candidate, _, error = _refine(
                template, terms, np.where(small, 0.0, candidate), data, setting, jacobian
            )
        if error < residual:
            coefficients, residual, refined = candidate, error, True
    pde = _pde(template, terms, coefficients, linear=False, **setting)
    shares = _shares(terms, coefficients, X)
    explained = residual <= unexplained_level
    return FieldFit(pde, modes, residual, explained, unexplained_level, shares, refined=refined)


def _refine(template, terms, coefficients, data: FieldData, setting, jacobian=None):
    """The kept terms' coefficients (and the gain) that make the model's own control step
    (:func:`stepper`) closest to the data's, from the trapezoid fit's: ``(coefficients,
    Jacobian, step error)``. Fitted on at most :data:`REFINE_TRANSITIONS` transitions spread
    over the data, by Gauss-Newton with one Jacobian, by finite differences at the start (the
    chord method: the step is nearly linear in its coefficients, and an iteration then costs
    one model step, not one per term); the error (:func:`step_error`) is on those
    transitions. ``jacobian``: an earlier call's, ``{coefficient index: column}``, whose
    columns are reused."""
    kept = np.flatnonzero(coefficients)
    rows = np.unique(np.linspace(0, len(data) - 1, min(len(data), REFINE_TRANSITIONS)).astype(int))
    sample = FieldData(*(a[rows] for a in (data.states, data.next_states, data.actions, data.mu)))
    scale = np.linalg.norm(sample.next_states - sample.states)

    def residuals(values: np.ndarray) -> np.ndarray:
        c = coefficients.copy()
        c[kept] = values
        predicted = stepper(_pde(template, terms, c, linear=False, **setting))(
            sample.states, sample.actions, sample.mu
        )
        return ((predicted - sample.next_states) / scale).ravel()

    values = coefficients[kept].copy()
    r = residuals(values)
    if not np.all(np.isfinite(r)):
        return coefficients, {}, float("inf")
    jacobian = dict(jacobian or {})
    for j, i in enumerate(kept):
        if i not in jacobian:
            h = 1e-6 * max(abs(values[j]), 1e-3)
            jacobian[i] = (residuals(values + h * np.eye(len(values))[j]) - r) / h
    J = np.stack([jacobian[i] for i in kept], axis=1)
    for _ in range(REFINE_ITERATIONS):
        trial_values = values + np.linalg.lstsq(J, -r, rcond=None)[0]
        trial = residuals(trial_values)
        if not np.linalg.norm(trial) < np.linalg.norm(r):  # a NaN is no better either
            break
        gain = 1.0 - np.linalg.norm(trial) / np.linalg.norm(r)
        values, r = trial_values, trial
        if gain < 1e-3:
            break
    out = coefficients.copy()
    out[kept] = values
    return out, jacobian, float(np.linalg.norm(r))  # r is scaled by the sample's change


def own_substeps(model: IdentifiedPDE, data: FieldData) -> int:
    """The flux-solver sub-steps per solver step of ``model``, at most its solver's own: the
    fewest at which its sub-step control refines none of ``data``'s states (KS and 2-D KS: 3
    and 4 of CNAB2's 15; a model fitted on the control step needs no finer step). Where
    every count refines some (Kolmogorov flow's turbulent states need more than the flow's
    own 15), the count that takes the fewest sub-steps over one solver step from each state,
    refinements counted (the largest of those that tie): it still saves on the slower ones."""
    y = torch.as_tensor(data.states)
    Y = model.grid.forward(y)

    def solver(substeps: int | None):
        trial = IdentifiedPDE.from_dict(model.template, {**model.to_dict(), "substeps": substeps})
        return make_solver(trial.default_solver, trial, trial.solvers)

    own = solver(None)
    peaks = own.peaks(Y, y)  # the state's speeds: the sub-steps change only their rate
    taken = {}
    for substeps in range(1, own.substeps + 1):
        level = solver(substeps).levels(peaks)
        if not level.any():
            return substeps
        taken[substeps] = int(np.sum(substeps * 2**level))
    return min(sorted(taken, reverse=True), key=taken.get)  # min keeps the first of a tie


def _pde(template, terms, coefficients, linear: bool, **setting) -> IdentifiedPDE:
    """The model of ``coefficients`` (the terms', then the gain); a linear fit takes the
    template's increments. ``setting``: the model's other arguments."""
    return IdentifiedPDE(
        template,
        {t.name: float(c) for t, c in zip(terms, coefficients, strict=False) if c},
        gain=float(coefficients[-1]),
        forcing_is_increment=linear and template.forcing_is_increment,
        **setting,
    )


def _shares(terms, coefficients, X) -> dict[str, float]:
    """Each kept term's share of the largest contribution, from its column of the trapezoid
    design ``X`` (its size over one step)."""
    contribution = np.abs(coefficients) * np.linalg.norm(X, axis=0)
    names = [t.name for t in terms] + ["u"]
    return {n: float(c / contribution.max()) for n, c in zip(names, contribution, strict=True) if c}
