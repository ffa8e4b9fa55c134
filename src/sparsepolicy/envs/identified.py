"""A PDE given by the coefficients of its terms: what identification from data returns.

A *field model* of a PDE of the product is written in the terms of the product's PDEs
(:mod:`sparsepolicy.envs.pde`): a linear symbol made of derivatives, each alone or times a
parameter; a polynomial nonlinearity; a forcing that is a parameter (or 1) times a Fourier
mode of the domain; and the actuation through the template PDE's own actuator shapes, with a
gain. On a 1-D domain the nonlinearity is conservative (``(y^n)_x``) or a reaction (``y^n``)::

    y_t = sum_p (a_p + sum_j b_pj mu_j) d^p y / dx^p + sum_n (c_n (y^n)_x + r_n y^n)
          + sum_j,m mu_j (f_jm cos(2 pi m x / L) + g_jm sin(2 pi m x / L)) + gain u(x);

on a 2-D one the derivatives are the isotropic ``lap y`` and ``lap^2 y`` and the first ones
``y_x``, ``y_y``, the nonlinearity a reaction or the gradient's square ``|grad y|^2`` (2-D
KS's), and the forcing modes run along ``x`` and along ``y``.

:func:`field_library` lists the candidate terms (one :class:`FieldTerm` each, the single source
of the names, the regression's features and the model's operators); :class:`IdentifiedPDE` is
the PDE of one set of coefficients on a template's grid, time line, sensors, actuators,
parameters and initial condition, so that every solver, ``modes``, ``check_pde``, the vector env
and the differentiable rollout run it unchanged.
"""

from __future__ import annotations

import functools
import hashlib
import json
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from sparsepolicy.envs.grid import PeriodicGrid, PeriodicGrid2D
from sparsepolicy.envs.pde import ParametricPDE
from sparsepolicy.envs.symmetry import LocalParameters

__all__ = ["DERIVATIVE_NAMES", "FieldTerm", "IdentifiedPDE", "field_library"]

#: The linear operators of a field model by the grid's dimension: on 1-D
#: ``d^p y / dx^p``, ``p = 0..4``; on 2-D the first derivatives and the isotropic ones.
DERIVATIVE_NAMES = {
    1: ("y", "y_x", "y_xx", "y_xxx", "y_xxxx"),
    2: ("y", "y_x", "y_y", "lap y", "lap^2 y"),
}

#: Powers of the polynomial nonlinearity.
POWERS = (2, 3)

KINDS = ("linear", "conservative", "reaction", "gradient", "forcing")

#: The nonlinear kinds a field model of each dimension holds (``gradient``: ``|grad y|^2``).
NONLINEAR_KINDS = {1: ("conservative", "reaction"), 2: ("reaction", "gradient")}

Grid = PeriodicGrid | PeriodicGrid2D


def spectra(grid: Grid, y: np.ndarray | torch.Tensor) -> torch.Tensor:
    """Flat spectra ``(N, n_modes)`` of flat fields ``(N, n_points)``: the grid's own
    transform, on arrays or tensors."""
    return grid.forward(torch.as_tensor(y))


@dataclass(frozen=True)
class FieldTerm:
    """One candidate term of a field model.

    Attributes:
        name: How the term prints (``"y_xx"``, ``"nu lap y"``, ``"(y^2)_x"``,
            ``"|grad y|^2"``, ``"mu cos(2 pi 2 x / L)"``): the key of its coefficient.
        kind: ``"linear"`` (the derivative ``operator``, times ``parameter``),
            ``"conservative"`` (``(y^power)_x``), ``"reaction"`` (``y^power``),
            ``"gradient"`` (``|grad y|^2``) or ``"forcing"`` (``parameter`` times a Fourier
            mode ``mode`` of ``trig`` along ``axis``).
        operator: The derivative of a linear term, one of :data:`DERIVATIVE_NAMES`.
        power: Power of a conservative or reaction term.
        parameter: Index of the parameter factor, ``None`` for none.
        mode: Wavenumber index ``m`` of a forcing mode, ``cos`` / ``sin(2 pi m x / L)``.
        trig: ``"cos"`` or ``"sin"`` for a forcing term.
        axis: ``"x"`` or ``"y"``, the direction of a forcing mode.
    """

    name: str
    kind: str
    operator: str = "y"
    power: int = 1
    parameter: int | None = None
    mode: int = 0
    trig: str = "cos"
    axis: str = "x"

    def spectrum(self, grid: Grid, Y: torch.Tensor, y: torch.Tensor, mu: torch.Tensor):
        """The term's value in Fourier space for states ``y (N, n_points)`` (``Y`` their
        spectra) and parameters ``mu (N, P)``: ``(N, n_modes)`` complex."""
        factor = 1.0 if self.parameter is None else mu[:, self.parameter : self.parameter + 1]
        if self.kind == "linear":
            return factor * torch.as_tensor(derivative_symbol(grid, self.operator)) * Y
        if self.kind == "conservative":
            return torch.as_tensor(derivative_symbol(grid, "y_x")) * spectra(grid, y**self.power)
        if self.kind == "reaction":
            return spectra(grid, y**self.power)
        if self.kind == "gradient":
            yx, yy = gradient(grid, Y)
            return spectra(grid, yx * yx + yy * yy)
        shape = torch.as_tensor(forcing_mode(grid, self.mode, self.trig, self.axis))
        return (factor * shape[None, :]).expand(Y.shape).to(Y.dtype)


def gradient(grid: PeriodicGrid2D, Y: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``(y_x, y_y)``, each ``(N, n_points)``, of spectra ``Y (N, n_modes)`` on a 2-D grid."""
    ikx, iky = _first_derivatives(grid)
    return grid.inverse(ikx * Y), grid.inverse(iky * Y)


@functools.lru_cache(maxsize=8)
def _first_derivatives(grid: PeriodicGrid2D) -> tuple[torch.Tensor, torch.Tensor]:
    # once per grid: a solver step asks for them at every stage
    return tuple(torch.as_tensor(derivative_symbol(grid, name)) for name in ("y_x", "y_y"))


def derivative_symbol(grid: Grid, operator: str) -> np.ndarray:
    """The symbol of the derivative ``operator`` (a name of :data:`DERIVATIVE_NAMES`) on the
    grid's spectral modes, ``(n_modes,)`` complex: ``(i k)^p`` on 1-D, with the Nyquist
    wavenumber zeroed (an odd derivative cannot act on the real Nyquist mode of a real signal,
    and no fit resolves that mode in time, so the model leaves it to its order-0 terms, as the
    authors' KS scheme does, whose Nyquist mode is frozen); on 2-D ``i kx``, ``i ky`` (the
    grid's wavevectors, Nyquist zeroed) and ``-|k|^2``, ``|k|^4`` (the grid's Laplacian)."""
    names = DERIVATIVE_NAMES[grid.ndim]
    if operator not in names:
        raise ValueError(f"no derivative {operator!r} on a {grid.ndim}-D grid; one of {names}")
    if grid.ndim == 1:
        k = grid.wavenumbers.copy()
        k[-1] = 0.0
        return (1j * k) ** names.index(operator)
    kx, ky = grid.wavevectors
    laplacian = grid.laplacian.astype(np.complex128)
    return {
        "y": np.ones_like(laplacian),
        "y_x": 1j * kx,
        "y_y": 1j * ky,
        "lap y": laplacian,
        "lap^2 y": laplacian**2,
    }[operator]


def forcing_mode(grid: Grid, mode: int, trig: str, axis: str = "x") -> np.ndarray:
    """The spectrum of ``cos`` or ``sin(2 pi mode x / L)`` (``axis`` ``"y"``: of ``y / L_y``)
    on the grid, ``(n_modes,)``."""
    if grid.ndim == 1:
        coordinate, length = grid.x, grid.length
    else:
        coordinate = grid.coordinates[0 if axis == "x" else 1]
        length = grid.length_x if axis == "x" else grid.length_y
    phase = 2.0 * np.pi * mode * coordinate / length
    field = np.cos(phase) if trig == "cos" else np.sin(phase)
    return spectra(grid, field[None, :])[0].numpy()


def field_library(
    grid: Grid, parameter_names: tuple[str, ...], forcing_modes: int = 4
) -> tuple[FieldTerm, ...]:
    """The candidate terms of a field model on ``grid``, in a fixed order: the derivatives
    (alone, then times each parameter), the nonlinear terms, the forcing modes ``m = 0..
    forcing_modes`` (1 times each, then each parameter times each; on 2-D along ``x``, then
    along ``y``). Forcing names print the domain's length: ``cos(2 pi 2 x / 22)``.

    Args:
        grid: The PDE's grid: its dimension chooses the derivatives and the nonlinear terms.
        parameter_names: The PDE's parameters.
        forcing_modes: Highest forcing wavenumber index.
    """
    factors: list[tuple[int | None, str]] = [(None, "")]
    factors += [(j, f"{name} ") for j, name in enumerate(parameter_names)]
    terms = [
        FieldTerm(f"{prefix}{name}", "linear", operator=name, parameter=j)
        for j, prefix in factors
        for name in DERIVATIVE_NAMES[grid.ndim]
    ]
    kinds = NONLINEAR_KINDS[grid.ndim]
    if "conservative" in kinds:
        terms += [FieldTerm(f"(y^{n})_x", "conservative", power=n) for n in POWERS]
    terms += [FieldTerm(f"y^{n}", "reaction", power=n) for n in POWERS]
    if "gradient" in kinds:
        terms.append(FieldTerm("|grad y|^2", "gradient"))
    axes = {"x": grid.length} if grid.ndim == 1 else {"x": grid.length_x, "y": grid.length_y}
    for j, prefix in factors:
        for axis, length in axes.items():
            for m in range(0 if axis == "x" else 1, forcing_modes + 1):
                for trig in ("cos", "sin") if m else ("cos",):
                    shape = "1" if m == 0 else f"{trig}(2 pi {m} {axis} / {length:g})"
                    name = (prefix.strip() if m == 0 and prefix else f"{prefix}{shape}").strip()
                    terms.append(
                        FieldTerm(name, "forcing", parameter=j, mode=m, trig=trig, axis=axis)
                    )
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
        conserves_mean: The state's mean stays what it starts at, as it did in the data
            (2-D KS leaves the mean of ``|grad y|^2`` out): the model's nonlinear term and
            forcing act on the other modes only.

    Raises:
        ValueError: A name outside the library, or a non-finite coefficient.
    """

    def __init__(
        self,
        template: ParametricPDE,
        coefficients: Mapping[str, float],
        gain: float,
        forcing_modes: int = 4,
        real_steps: int = 0,
        forcing_is_increment: bool = False,
        conserves_mean: bool = False,
    ):
        grid = template.grid
        library = {t.name: t for t in field_library(grid, template.parameters.names, forcing_modes)}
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
        self.conserves_mean = bool(conserves_mean)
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
            (t, values[t.name]) for t in self.terms if t.kind in NONLINEAR_KINDS[grid.ndim]
        ]
        kinds = {t.kind for t, _ in self._nonlinear}
        # one kind of power is a pointwise flux G F[flux(y)], the solvers' fused path; else
        # (both kinds, the gradient's square, or a reaction held off the mean) the whole
        # nonlinear term (nonlinearity)
        self._whole = (
            len(kinds) == 2 or "gradient" in kinds or (self.conserves_mean and "reaction" in kinds)
        )
        self.reaction = kinds == {"reaction"}
        flux = [0.0] * (max(POWERS) + 1)
        for t, c in self._nonlinear:
            if t.kind != "gradient":
                flux[t.power] = c if self.reaction else -c  # G = -i k turns (y^n)_x into -c
        self.polynomial_flux = tuple(flux) if any(flux) and not self._whole else None
        # the 2-D PDEs dealias their nonlinear term by the 2/3 rule; a conserved mean gets none
        mask = grid.dealias.copy() if grid.ndim == 2 else np.ones(grid.n_modes)
        if self.conserves_mean:
            mask[0] = 0.0
        self._mask = torch.as_tensor(mask)[None, :]
        # each linear term once as its symbol (1, n_modes), its coefficient folded in
        self._linear = [
            (t.parameter, torch.as_tensor(values[t.name] * derivative_symbol(grid, t.operator)))
            for t in self.terms
            if t.kind == "linear"
        ]
        forcing = np.zeros((1 + template.parameters.dim, grid.n_modes), np.complex128)
        for t in self.terms:
            if t.kind == "forcing":
                row = 0 if t.parameter is None else 1 + t.parameter
                forcing[row] += values[t.name] * forcing_mode(grid, t.mode, t.trig, t.axis)
        if self.conserves_mean:
            forcing[:, 0] = 0.0
        self._forcing = torch.as_tensor(forcing)
        self._has_forcing = bool(np.any(forcing))
        gradient = [c for t, c in self._nonlinear if t.kind == "gradient"]
        self._gradient_speed = 2.0 * abs(gradient[0]) if gradient else None

    @property
    def has_nonlinearity(self) -> bool:
        return self._whole

    @property
    def flux_symbol(self) -> np.ndarray:
        if self.reaction:
            return np.ones(self.grid.n_modes, dtype=np.complex128)
        return super().flux_symbol

    def nonlinearity(self, Y: torch.Tensor, y: torch.Tensor) -> torch.Tensor | None:
        if not self._whole:
            return None
        out = torch.zeros_like(Y)
        mu = torch.zeros((Y.shape[0], 0), dtype=torch.float64)  # no nonlinear term has one
        for term, c in self._nonlinear:
            out = out + c * term.spectrum(self.grid, Y, y, mu)
        return self._mask * out

    def advection_speed(self, Y: torch.Tensor, y: torch.Tensor) -> torch.Tensor | None:
        if self._gradient_speed is None:
            return None
        # c |grad y|^2 carries a perturbation at the velocity 2 c grad y (2-D KS: grad y)
        yx, yy = gradient(self.grid, Y)
        return self._gradient_speed * torch.sqrt(yx * yx + yy * yy).amax(dim=1)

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
            "conserves_mean": self.conserves_mean,
        }

    @classmethod
    def from_dict(cls, template: ParametricPDE, model: Mapping[str, Any]) -> IdentifiedPDE:
        """The model of :meth:`to_dict`'s data on ``template`` (a file before a key was
        written gets its default)."""
        return cls(
            template,
            model["coefficients"],
            gain=model["gain"],
            forcing_modes=model["forcing_modes"],
            real_steps=model["real_steps"],
            forcing_is_increment=model.get("forcing_is_increment", False),
            conserves_mean=model.get("conserves_mean", False),
        )

    def costing(self, real_steps: int) -> IdentifiedPDE:
        """The same model, its identification counted as ``real_steps`` control steps."""
        return IdentifiedPDE.from_dict(self.template, {**self.to_dict(), "real_steps": real_steps})
