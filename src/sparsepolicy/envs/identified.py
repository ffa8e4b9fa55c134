"""A PDE given by the coefficients of its terms: what identification from data returns.

A *field model* of a 1-D PDE of the product is written in the terms of the product's PDEs
(:mod:`sparsepolicy.envs.pde`): a linear symbol made of derivatives, each alone or times a
parameter; a polynomial nonlinearity, conservative (``(y^n)_x``) or a reaction (``y^n``);
a forcing that is a parameter (or 1) times a Fourier mode of the domain; and the actuation
through the template PDE's own actuator shapes, with a gain::

    y_t = sum_p (a_p + sum_j b_pj mu_j) d^p y / dx^p + sum_n (c_n (y^n)_x + r_n y^n)
          + sum_j,m mu_j (f_jm cos(2 pi m x / L) + g_jm sin(2 pi m x / L)) + gain u(x).

:func:`field_library` lists the candidate terms (one :class:`FieldTerm` each, the single source
of the names, the regression's features and the model's operators); :class:`IdentifiedPDE` is
the PDE of one set of coefficients on a template's grid, time line, sensors, actuators,
parameters and initial condition, so that every solver, ``modes``, ``check_pde``, the vector env
and the differentiable rollout run it unchanged.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from sparsepolicy.envs.grid import PeriodicGrid
from sparsepolicy.envs.pde import ParametricPDE
from sparsepolicy.envs.symmetry import LocalParameters

__all__ = ["DERIVATIVE_NAMES", "FieldTerm", "IdentifiedPDE", "field_library"]

#: The name of ``d^p y / dx^p``, ``p = 0..4``.
DERIVATIVE_NAMES = ("y", "y_x", "y_xx", "y_xxx", "y_xxxx")

#: Powers of the polynomial nonlinearity.
POWERS = (2, 3)

KINDS = ("linear", "conservative", "reaction", "forcing")


@dataclass(frozen=True)
class FieldTerm:
    """One candidate term of a field model.

    Attributes:
        name: How the term prints (``"y_xx"``, ``"nu y_xx"``, ``"(y^2)_x"``,
            ``"mu cos(2 pi 2 x / L)"``): the key of its coefficient.
        kind: ``"linear"`` (``order``-th derivative, times ``parameter``),
            ``"conservative"`` (``(y^power)_x``), ``"reaction"`` (``y^power``) or
            ``"forcing"`` (``parameter`` times a Fourier mode ``mode`` of ``trig``).
        order: Derivative order of a linear term.
        power: Power of a nonlinear term.
        parameter: Index of the parameter factor, ``None`` for none.
        mode: Wavenumber index ``m`` of a forcing mode, ``cos`` / ``sin(2 pi m x / L)``.
        trig: ``"cos"`` or ``"sin"`` for a forcing term.
    """

    name: str
    kind: str
    order: int = 0
    power: int = 1
    parameter: int | None = None
    mode: int = 0
    trig: str = "cos"

    def spectrum(self, grid: PeriodicGrid, Y: np.ndarray, y: np.ndarray, mu: np.ndarray):
        """The term's value in Fourier space for states ``y (N, Nx)`` (``Y`` their rfft) and
        parameters ``mu (N, P)``: ``(N, n_modes)`` complex."""
        factor = 1.0 if self.parameter is None else mu[:, self.parameter : self.parameter + 1]
        if self.kind == "linear":
            return factor * derivative_symbol(grid, self.order) * Y
        if self.kind == "conservative":
            return derivative_symbol(grid, 1) * np.fft.rfft(y**self.power, axis=1)
        if self.kind == "reaction":
            return np.fft.rfft(y**self.power, axis=1)
        return np.broadcast_to(factor * forcing_mode(grid, self.mode, self.trig)[None, :], Y.shape)


def derivative_symbol(grid: PeriodicGrid, order: int) -> np.ndarray:
    """``(i k)^order`` on the grid's rfft modes, with the Nyquist wavenumber zeroed: an odd
    derivative cannot act on the real Nyquist mode of a real signal, and no fit resolves that
    mode in time, so the model leaves it to its order-0 terms (as the authors' KS scheme
    does, whose Nyquist mode is frozen)."""
    k = grid.wavenumbers.copy()
    if grid.n_points % 2 == 0:
        k[-1] = 0.0
    return (1j * k) ** order


def forcing_mode(grid: PeriodicGrid, mode: int, trig: str) -> np.ndarray:
    """rfft of ``cos`` or ``sin(2 pi mode x / L)`` on the grid, ``(n_modes,)``."""
    phase = 2.0 * np.pi * mode * grid.x / grid.length
    return np.fft.rfft(np.cos(phase) if trig == "cos" else np.sin(phase))


def field_library(
    parameter_names: tuple[str, ...], forcing_modes: int = 4, domain: float | None = None
) -> tuple[FieldTerm, ...]:
    """The candidate terms of a field model, in a fixed order: the derivatives (alone, then
    times each parameter), the nonlinear terms, the forcing modes ``m = 0..forcing_modes``
    (1 times each, then each parameter times each).

    Args:
        parameter_names: The PDE's parameters.
        forcing_modes: Highest forcing wavenumber index.
        domain: The domain length ``L`` as the forcing names print it (``None``: ``L``).
    """
    length = "L" if domain is None else f"{domain:g}"
    factors: list[tuple[int | None, str]] = [(None, "")]
    factors += [(j, f"{name} ") for j, name in enumerate(parameter_names)]
    terms = [
        FieldTerm(f"{prefix}{name}", "linear", order=p, parameter=j)
        for j, prefix in factors
        for p, name in enumerate(DERIVATIVE_NAMES)
    ]
    terms += [FieldTerm(f"(y^{n})_x", "conservative", power=n) for n in POWERS]
    terms += [FieldTerm(f"y^{n}", "reaction", power=n) for n in POWERS]
    for j, prefix in factors:
        for m in range(forcing_modes + 1):
            for trig in ("cos", "sin") if m else ("cos",):
                shape = "1" if m == 0 else f"{trig}(2 pi {m} x / {length})"
                name = (prefix.strip() if m == 0 and prefix else f"{prefix}{shape}").strip()
                terms.append(FieldTerm(name, "forcing", parameter=j, mode=m, trig=trig))
    return tuple(terms)


class IdentifiedPDE(ParametricPDE):
    """The PDE of a field model: ``coefficients`` of :func:`field_library` terms on a template
    PDE's grid, parameters, time line, sensors, actuators and initial condition.

    Args:
        template: The PDE the model stands for (its dynamics are not used, its setting is).
        coefficients: ``{term name: coefficient}`` of the model's nonzero terms.
        gain: Factor on the template's actuation ``u(x)`` (a rate: the model's actuation is
            ``gain * (action_scale * a) @ actuators`` per unit time).
        forcing_modes: The library's highest forcing mode (names must be of that library).
        real_steps: Control steps of the true PDE the model cost (its identification): a run
            inside the model starts its count of real steps there.
        forcing_is_increment: The actuation and forcing are increments per solver step, as
            the template's are where it says so (controlgym's CDR); only a linear model.

    Raises:
        ValueError: A 2-D template, a name outside the library, or a non-finite coefficient.
    """

    def __init__(
        self,
        template: ParametricPDE,
        coefficients: Mapping[str, float],
        gain: float,
        forcing_modes: int = 4,
        real_steps: int = 0,
        forcing_is_increment: bool = False,
    ):
        if not isinstance(template.grid, PeriodicGrid):
            raise ValueError("field models are 1-D: the template's grid must be a PeriodicGrid")
        library = {
            t.name: t
            for t in field_library(template.parameters.names, forcing_modes, template.grid.length)
        }
        unknown = sorted(set(coefficients) - set(library))
        if unknown:
            raise ValueError(f"coefficients name terms outside the field library: {unknown}")
        values = {name: float(c) for name, c in coefficients.items() if c != 0}
        if not all(np.isfinite(list(values.values()))) or not np.isfinite(gain):
            raise ValueError("a field model's coefficients and gain must be finite")
        self.template = template
        self.coefficients = values
        self.gain = float(gain)
        self.forcing_modes = int(forcing_modes)
        self.real_steps = int(real_steps)
        self.forcing_is_increment = bool(forcing_is_increment)
        self.terms = tuple(library[name] for name in values)
        dynamics = {k: v for k, v in self.to_dict().items() if k != "real_steps"}
        digest = hashlib.sha1(json.dumps(dynamics, sort_keys=True).encode()).hexdigest()
        self.name = f"model-{template.name}-{digest[:12]}"  # its own cached transients
        for attribute in ("grid", "parameters", "timeline", "sensor_indices", "blowup_bound"):
            setattr(self, attribute, getattr(template, attribute))
        self.alpha = template.alpha
        # the gain goes into the shapes, not action_scale, so the action cost c2 stays the
        # template's; it is a rate (a template's increment per solver step is 1 / dt of one)
        self.actuators = self.gain * np.asarray(template.actuators, dtype=np.float64)
        self.action_scale = float(template.action_scale)
        self._nonlinear = [
            (t, values[t.name]) for t in self.terms if t.kind in ("conservative", "reaction")
        ]
        kinds = {t.kind for t, _ in self._nonlinear}
        # one kind is a pointwise flux G F[flux(y)], the solvers' fused path; both kinds
        # together are the whole nonlinear term (nonlinearity)
        self._mixed = len(kinds) == 2
        self.reaction = kinds == {"reaction"}
        flux = [0.0] * (max(POWERS) + 1)
        for t, c in self._nonlinear:
            flux[t.power] = c if self.reaction else -c  # G = -i k turns (y^n)_x into -c
        self.polynomial_flux = tuple(flux) if any(flux) and not self._mixed else None
        # each linear term once as its symbol (1, n_modes), its coefficient folded in
        self._linear = [
            (t.parameter, torch.as_tensor(values[t.name] * derivative_symbol(self.grid, t.order)))
            for t in self.terms
            if t.kind == "linear"
        ]
        forcing = np.zeros((1 + template.parameters.dim, self.grid.n_modes), np.complex128)
        for t in self.terms:
            if t.kind == "forcing":
                row = 0 if t.parameter is None else 1 + t.parameter
                forcing[row] += values[t.name] * forcing_mode(self.grid, t.mode, t.trig)
        self._forcing = torch.as_tensor(forcing)
        self._has_forcing = bool(np.any(forcing))

    @property
    def has_nonlinearity(self) -> bool:
        return self._mixed

    @property
    def flux_symbol(self) -> np.ndarray:
        if self.reaction:
            return np.ones(self.grid.n_modes, dtype=np.complex128)
        return super().flux_symbol

    def nonlinearity(self, Y: torch.Tensor, y: torch.Tensor) -> torch.Tensor | None:
        if not self._mixed:
            return None
        ik = torch.as_tensor(derivative_symbol(self.grid, 1))
        out = torch.zeros_like(Y)
        for term, c in self._nonlinear:
            power = torch.fft.rfft(y**term.power, dim=-1)
            out = out + c * (ik * power if term.kind == "conservative" else power)
        return out

    def linear_symbol(self, mu: torch.Tensor) -> torch.Tensor:
        out = torch.zeros((mu.shape[0], self.grid.n_modes), dtype=torch.complex128)
        for parameter, symbol in self._linear:
            factor = 1.0 if parameter is None else mu[:, parameter : parameter + 1]
            out = out + factor * symbol[None, :]
        if all(parameter is None for parameter, _ in self._linear):
            out = out[:1]
        # a real symbol stays real: the solvers' exact and fused paths take it as it is
        return out.real if torch.all(out.imag == 0) else out

    def parametric_forcing(self, mu: torch.Tensor) -> torch.Tensor | None:
        if not self._has_forcing:
            return None
        weights = torch.cat([torch.ones_like(mu[:, :1]), mu], dim=1).to(torch.complex128)
        return weights @ self._forcing

    def initial_condition(self, rng: np.random.Generator) -> np.ndarray:
        return self.template.initial_condition(rng)

    def local_parameters(self) -> LocalParameters:
        return self.template.local_parameters()

    def to_dict(self) -> dict[str, Any]:
        """The model as data (JSON-serialisable): the template's registry name is the
        caller's to add."""
        return {
            "coefficients": dict(self.coefficients),
            "gain": self.gain,
            "forcing_modes": self.forcing_modes,
            "real_steps": self.real_steps,
            "forcing_is_increment": self.forcing_is_increment,
        }

    def costing(self, real_steps: int) -> IdentifiedPDE:
        """The same model, its identification counted as ``real_steps`` control steps."""
        return IdentifiedPDE(
            self.template,
            self.coefficients,
            self.gain,
            self.forcing_modes,
            real_steps,
            self.forcing_is_increment,
        )
