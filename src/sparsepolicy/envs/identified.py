"""A PDE given by the coefficients of its terms: what identification from data returns.

A *field model* of a PDE of the product is written in the terms of the product's PDEs
(:mod:`sparsepolicy.envs.pde`): a linear symbol made of derivatives, each alone or times a
parameter; a polynomial nonlinearity; a forcing that is a parameter (or 1) times a Fourier
mode of the domain; and the actuation through the template PDE's own actuator shapes, with a
gain. On a 1-D domain the nonlinearity is conservative (``(y^n)_x``) or a reaction (``y^n``)::

    y_t = sum_p (a_p + sum_j b_pj mu_j) d^p y / dx^p + sum_n (c_n (y^n)_x + r_n y^n)
          + sum_j,m mu_j (f_jm cos(2 pi m x / L) + g_jm sin(2 pi m x / L)) + gain u(x);

on a 2-D one the derivatives are the isotropic ``lap y`` and ``lap^2 y`` and the first ones
``y_x``, ``y_y``; the nonlinearity a reaction, the gradient's square ``|grad y|^2`` (2-D
KS's) or, for a vorticity ``y`` with streamfunction ``psi`` (``-lap psi = y``), its advection
``J(psi, y) = psi_y y_x - psi_x y_y``; the first derivatives of ``y`` and ``psi`` times a
Fourier mode of the domain (the advection by a steady flow and of its vorticity: Kolmogorov
flow's departure from its laminar flow); the forcing modes run along ``x`` and along ``y``,
and a parameter whose range is positive enters as its inverse as well (a Reynolds number
as the viscosity ``1 / Re``).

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
from sparsepolicy.envs.parameters import ParameterSpace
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

#: The kinds a field model of each dimension computes in physical space, its nonlinear term
#: (``gradient``: ``|grad y|^2``; ``advection``: ``J(psi, y)``; ``modulated``: a first
#: derivative of ``y`` or ``psi`` times a Fourier mode).
NONLINEAR_KINDS = {
    1: ("conservative", "reaction"),
    2: ("reaction", "gradient", "advection", "modulated"),
}

#: The derivatives a ``modulated`` term multiplies by a Fourier mode.
MODULATED = ("y_x", "y_y", "psi_x", "psi_y")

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
            ``"|grad y|^2"``, ``"mu cos(2 pi 2 x / L)"``, ``"sin(4 y) psi_x"``): the key of
            its coefficient.
        kind: ``"linear"`` (the derivative ``operator``, times the parameter factor),
            ``"conservative"`` (``(y^power)_x``), ``"reaction"`` (``y^power``),
            ``"gradient"`` (``|grad y|^2``), ``"advection"`` (``J(psi, y)``),
            ``"modulated"`` (the derivative ``operator`` of :data:`MODULATED` times a Fourier
            mode ``mode`` of ``trig`` along ``axis``) or ``"forcing"`` (the parameter factor
            times that mode).
        operator: The derivative of a linear term, one of :data:`DERIVATIVE_NAMES`.
        power: Power of a conservative or reaction term.
        parameter: Index of the parameter factor, ``None`` for none.
        inverse: The factor is ``1 / mu_parameter``, not ``mu_parameter``.
        mode: Wavenumber index ``m`` of a forcing mode, ``cos`` / ``sin(2 pi m x / L)``.
        trig: ``"cos"`` or ``"sin"`` for a forcing term.
        axis: ``"x"`` or ``"y"``, the direction of a forcing mode.
    """

    name: str
    kind: str
    operator: str = "y"
    power: int = 1
    parameter: int | None = None
    inverse: bool = False
    mode: int = 0
    trig: str = "cos"
    axis: str = "x"

    def factor(self, mu: torch.Tensor | np.ndarray):
        """The parameter factor of each row of ``mu (N, P)``, ``(N, 1)`` (or 1)."""
        if self.parameter is None:
            return 1.0
        value = mu[:, self.parameter : self.parameter + 1]
        return 1.0 / value if self.inverse else value

    def spectrum(
        self,
        grid: Grid,
        Y: torch.Tensor,
        y: torch.Tensor,
        mu: torch.Tensor,
        fields: Fields | None = None,
    ):
        """The term's value in Fourier space for states ``y (N, n_points)`` (``Y`` their
        spectra) and parameters ``mu (N, P)``: ``(N, n_modes)`` complex. ``fields``: the
        states' :class:`Fields`, shared by the terms that ask for their derivatives."""
        factor = self.factor(mu)
        if self.kind == "linear":
            return factor * torch.as_tensor(derivative_symbol(grid, self.operator)) * Y
        if self.kind == "forcing":
            shape = torch.as_tensor(forcing_mode(grid, self.mode, self.trig, self.axis))
            return (factor * shape[None, :]).expand(Y.shape).to(Y.dtype)
        value = spectra(grid, self.pointwise(fields or Fields(grid, Y, y)))
        if self.kind == "conservative":
            return torch.as_tensor(derivative_symbol(grid, "y_x")) * value
        return value

    def pointwise(self, fields: Fields) -> torch.Tensor:
        """A nonlinear term's value on the grid's points, ``(N, n_points)``: a conservative
        term's flux ``y^power`` (its ``x``-derivative is taken in Fourier space)."""
        if self.kind in ("conservative", "reaction"):
            return fields.y**self.power
        if self.kind == "gradient":
            return fields["y_x"] ** 2 + fields["y_y"] ** 2
        if self.kind == "advection":
            return fields["psi_y"] * fields["y_x"] - fields["psi_x"] * fields["y_y"]
        mode = _mode_field(fields.grid, self.mode, self.trig, self.axis)
        return mode * fields[self.operator]


class Fields:
    """States ``y (N, n_points)`` and their spectra ``Y``, with the first derivatives of ``y``
    and of its streamfunction (``"y_x"``, ``"y_y"``, ``"psi_x"``, ``"psi_y"``) computed once,
    when first asked for: the nonlinear terms of one model step share them."""

    def __init__(self, grid: Grid, Y: torch.Tensor, y: torch.Tensor):
        self.grid, self.Y, self.y = grid, Y, y
        self._derivatives: dict[str, torch.Tensor] = {}

    def __getitem__(self, name: str) -> torch.Tensor:
        if name not in self._derivatives:
            field, _ = name.split("_")
            of = self.Y if field == "y" else streamfunction(self.grid, self.Y)
            dx, dy = gradient(self.grid, of)
            self._derivatives.update({f"{field}_x": dx, f"{field}_y": dy})
        return self._derivatives[name]


def streamfunction(grid: PeriodicGrid2D, Y: torch.Tensor) -> torch.Tensor:
    """The spectra of ``psi`` with ``-lap psi = y`` (mean 0), of spectra ``Y (N, n_modes)``."""
    return _inverse_laplacian(grid) * Y


@functools.lru_cache(maxsize=8)
def _inverse_laplacian(grid: PeriodicGrid2D) -> torch.Tensor:
    k2 = -grid.laplacian
    return torch.as_tensor(np.where(k2 > 0, 1.0 / np.where(k2 > 0, k2, 1.0), 0.0))


@functools.lru_cache(maxsize=64)
def _mode_field(grid: Grid, mode: int, trig: str, axis: str) -> torch.Tensor:
    """``cos`` or ``sin(2 pi mode x / L)`` on the grid's points, ``(n_points,)``."""
    if grid.ndim == 1:
        coordinate, length = grid.x, grid.length
    else:
        coordinate = grid.coordinates[0 if axis == "x" else 1]
        length = grid.length_x if axis == "x" else grid.length_y
    phase = 2.0 * np.pi * mode * coordinate / length
    return torch.as_tensor(np.cos(phase) if trig == "cos" else np.sin(phase))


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
    return spectra(grid, _mode_field(grid, mode, trig, axis)[None, :])[0].numpy()


def field_library(
    grid: Grid, parameters: ParameterSpace, forcing_modes: int = 4
) -> tuple[FieldTerm, ...]:
    """The candidate terms of a field model on ``grid``, in a fixed order: the derivatives
    (alone, then times each parameter factor), the nonlinear terms, on 2-D the modulated
    first derivatives, then the forcing modes ``m = 0..forcing_modes`` (1 times each, then
    each factor times each; on 2-D along ``x``, then along ``y``). Mode names print the
    domain's length (``cos(2 pi 2 x / 22)``; ``cos(2 x)`` on a side of ``2 pi``).

    Args:
        grid: The PDE's grid: its dimension chooses the derivatives and the nonlinear terms.
        parameters: The PDE's parameters: each is a factor, and on 2-D one of positive
            range its inverse too.
        forcing_modes: Highest forcing wavenumber index.
    """
    factors: list[tuple[int | None, bool, str]] = [(None, False, "")]
    factors += [(j, False, f"{name} ") for j, name in enumerate(parameters.names)]
    if grid.ndim == 2:
        factors += [
            (j, True, f"(1/{name}) ")
            for j, name in enumerate(parameters.names)
            if parameters.low[j] > 0
        ]
    terms = [
        FieldTerm(f"{prefix}{name}", "linear", operator=name, parameter=j, inverse=inverse)
        for j, inverse, prefix in factors
        for name in DERIVATIVE_NAMES[grid.ndim]
    ]
    kinds = NONLINEAR_KINDS[grid.ndim]
    if "conservative" in kinds:
        terms += [FieldTerm(f"(y^{n})_x", "conservative", power=n) for n in POWERS]
    terms += [FieldTerm(f"y^{n}", "reaction", power=n) for n in POWERS]
    if grid.ndim == 2:
        terms.append(FieldTerm("|grad y|^2", "gradient"))
        terms.append(FieldTerm("J(psi, y)", "advection"))
    axes = {"x": grid.length} if grid.ndim == 1 else {"x": grid.length_x, "y": grid.length_y}
    modes = [
        (axis, m, trig, _mode_name(trig, m, axis, length))
        for axis, length in axes.items()
        for m in range(1, forcing_modes + 1)
        for trig in ("cos", "sin")
    ]
    if grid.ndim == 2:
        terms += [
            FieldTerm(f"{shape} {op}", "modulated", operator=op, mode=m, trig=trig, axis=axis)
            for axis, m, trig, shape in modes
            for op in MODULATED
        ]
    for j, inverse, prefix in factors:
        shapes = [("x", 0, "cos", "1"), *modes]
        for axis, m, trig, shape in shapes:
            name = (prefix.strip() if m == 0 and prefix else f"{prefix}{shape}").strip()
            terms.append(
                FieldTerm(
                    name, "forcing", parameter=j, inverse=inverse, mode=m, trig=trig, axis=axis
                )
            )
    return tuple(terms)


def _mode_name(trig: str, mode: int, axis: str, length: float) -> str:
    if np.isclose(length, 2.0 * np.pi):
        return f"{trig}({mode} {axis})"
    return f"{trig}(2 pi {mode} {axis} / {length:g})"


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
        substeps: The flux solvers' sub-steps per solver step (``None``: each solver's
            own, as the template steps; a fit chooses them from its data).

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
        substeps: int | None = None,
    ):
        grid = template.grid
        library = {t.name: t for t in field_library(grid, template.parameters, forcing_modes)}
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
        self.solver_substeps = None if substeps is None else int(substeps)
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
        # powers of one kind alone are a pointwise flux G F[flux(y)], the solvers' fused path
        # (a reaction only where the mean may move); any other term is the whole nonlinear
        # term (nonlinearity)
        self.reaction = kinds == {"reaction"}
        pointwise = kinds == {"conservative"} or (self.reaction and not self.conserves_mean)
        self._whole = bool(kinds) and not pointwise
        flux = [0.0] * (max(POWERS) + 1)
        for t, c in self._nonlinear if pointwise else ():
            flux[t.power] = c if self.reaction else -c  # G = -i k turns (y^n)_x into -c
        self.polynomial_flux = tuple(flux) if pointwise else None
        # the whole term's parts: summed on the grid's points, and the conservative fluxes,
        # differentiated in Fourier space (one transform each)
        self._on_points = [(t, c) for t, c in self._nonlinear if t.kind != "conservative"]
        self._fluxes = [(t, c) for t, c in self._nonlinear if t.kind == "conservative"]
        self._flux_derivative = torch.as_tensor(derivative_symbol(grid, "y_x"))[None, :]
        # the 2-D PDEs dealias their nonlinear term by the 2/3 rule; a conserved mean gets none
        mask = grid.dealias.copy() if grid.ndim == 2 else np.ones(grid.n_modes)
        if self.conserves_mean:
            mask[0] = 0.0
        self._mask = torch.as_tensor(mask)[None, :]
        # each linear term once as its symbol (1, n_modes), its coefficient folded in
        self._linear = [
            (t, torch.as_tensor(values[t.name] * derivative_symbol(grid, t.operator)))
            for t in self.terms
            if t.kind == "linear"
        ]
        # the forcing's spectrum per parameter factor, the coefficients folded in
        forcing: dict[tuple, tuple[FieldTerm, np.ndarray]] = {}
        for t in self.terms:
            if t.kind == "forcing":
                key = (t.parameter, t.inverse)
                shape = values[t.name] * forcing_mode(grid, t.mode, t.trig, t.axis)
                if self.conserves_mean:
                    shape[0] = 0.0
                forcing[key] = (t, forcing.get(key, (t, 0.0))[1] + shape)
        self._forcing = [
            (t, torch.as_tensor(shape)) for t, shape in forcing.values() if np.any(shape)
        ]
        # the velocity at which the nonlinear term carries a perturbation of the state, on
        # the points: c |grad y|^2 at -2 c grad y, c J(psi, y) at -c (psi_y, -psi_x), a mode
        # m times y_x (or y_y) at -c m along x (or y); they add as vectors (Kolmogorov
        # flow's laminar flow and its departure's velocity)
        carriers = {
            kind: sum(c for t, c in self._nonlinear if t.kind == kind)
            for kind in ("gradient", "advection")
        }
        self._carriers = {kind: c for kind, c in carriers.items() if c}
        steady = np.zeros((2, grid.n_points)) if grid.ndim == 2 else None
        for t, c in self._nonlinear if grid.ndim == 2 else ():
            if t.kind == "modulated" and t.operator[0] == "y":
                mode = _mode_field(grid, t.mode, t.trig, t.axis).numpy()
                steady[0 if t.operator == "y_x" else 1] -= c * mode
        self._steady = None if steady is None or not steady.any() else torch.as_tensor(steady)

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
        fields = Fields(self.grid, Y, y)  # a whole term has a part on the points
        out = spectra(self.grid, sum(c * t.pointwise(fields) for t, c in self._on_points))
        if self._fluxes:
            flux = sum(c * t.pointwise(fields) for t, c in self._fluxes)
            out = out + self._flux_derivative * spectra(self.grid, flux)
        return self._mask * out

    def advection_speed(self, Y: torch.Tensor, y: torch.Tensor) -> torch.Tensor | None:
        carriers = self._carriers
        if self.grid.ndim == 1 or not (carriers or self._steady is not None):
            return None
        ux = torch.zeros_like(y) if self._steady is None else self._steady[0].expand_as(y)
        uy = torch.zeros_like(y) if self._steady is None else self._steady[1].expand_as(y)
        if "gradient" in carriers:
            yx, yy = gradient(self.grid, Y)
            ux, uy = ux - 2.0 * carriers["gradient"] * yx, uy - 2.0 * carriers["gradient"] * yy
        if "advection" in carriers:
            px, py = gradient(self.grid, streamfunction(self.grid, Y))
            ux, uy = ux - carriers["advection"] * py, uy + carriers["advection"] * px
        return torch.sqrt(ux * ux + uy * uy).amax(dim=1)

    def linear_symbol(self, mu: torch.Tensor) -> torch.Tensor:
        out = torch.zeros((mu.shape[0], self.grid.n_modes), dtype=torch.complex128)
        for term, symbol in self._linear:
            out = out + term.factor(mu) * symbol[None, :]
        if all(term.parameter is None for term, _ in self._linear):
            out = out[:1]
        # a real symbol stays real: the solvers' exact and fused paths take it as it is
        return out.real if torch.all(out.imag == 0) else out

    def parametric_forcing(self, mu: torch.Tensor) -> torch.Tensor | None:
        if not self._forcing:
            return None
        out = torch.zeros((mu.shape[0], self.grid.n_modes), dtype=torch.complex128)
        for term, shape in self._forcing:
            out = out + term.factor(mu) * shape[None, :]
        return out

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
            "substeps": self.solver_substeps,
        }

    @classmethod
    def from_dict(cls, template: ParametricPDE, model: Mapping[str, Any]) -> IdentifiedPDE:
        """The model of :meth:`to_dict`'s data on ``template`` (a file written before a key
        existed gets what it was made with: no held mean, the solver's own sub-steps)."""
        return cls(
            template,
            model["coefficients"],
            gain=model["gain"],
            forcing_modes=model["forcing_modes"],
            real_steps=model["real_steps"],
            forcing_is_increment=model.get("forcing_is_increment", False),
            conserves_mean=model.get("conserves_mean", False),
            substeps=model.get("substeps"),  # an older file steps as its template did
        )

    def costing(self, real_steps: int) -> IdentifiedPDE:
        """The same model, its identification counted as ``real_steps`` control steps."""
        return IdentifiedPDE.from_dict(self.template, {**self.to_dict(), "real_steps": real_steps})
