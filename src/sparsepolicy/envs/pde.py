"""What a controlled parametric PDE is, independent of how it is integrated.

A PDE on a periodic 1-D or 2-D domain is written in Fourier space as

    Y_t = l(k; mu) Y + s(mu) G(k) F[flux(y)] + f(k; mu) + F[u],

with a diagonal linear symbol ``l``, an optional pointwise nonlinearity ``s G F[flux(y)]``
(``G = -i k`` for the conservative ``-d/dx flux(y)``, ``G = 1`` for a reaction; ``s`` a
per-parameter factor, 1 by default), a parametric forcing ``f`` and the actuation
``u(x) = sum_i a_i psi_i(x)``, additive as written or bilinear, ``F[u y]`` in its place (the
control modulates a reaction rate: harvesting, a toxin, a catalyst). A nonlinearity that is no
pointwise flux (2-D advection ``-u . grad w``, KS's ``-|grad y|^2 / 2``) is given whole, in
Fourier space, by :meth:`ParametricPDE.nonlinearity` in place of ``s G F[flux(y)]``. Fields and
spectra are flat arrays in 2-D too (:mod:`sparsepolicy.envs.grid`). A new PDE is one small
subclass of :class:`ParametricPDE` that supplies these pieces; the solvers in
:mod:`sparsepolicy.envs.solvers` do the time stepping and the environments do the rest. The
registry (:mod:`sparsepolicy.envs.registry`) makes it a gymnasium id, a ``--env`` name and a set
of presets.
"""

from __future__ import annotations

import abc
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import torch

from sparsepolicy.envs.grid import PeriodicGrid, PeriodicGrid2D
from sparsepolicy.envs.parameters import ParameterSpace
from sparsepolicy.envs.symmetry import LocalLayout, LocalParameters, local_layout

__all__ = ["ParametricPDE", "Timeline"]


@dataclass(frozen=True)
class Timeline:
    """Time line of one episode, in solver steps of length ``dt`` (time units).

    The PDE runs uncontrolled for ``warmup_steps`` solver steps, then each action is held for
    ``steps_per_action`` solver steps, for ``n_control_steps`` actions.
    """

    dt: float
    warmup_steps: int
    steps_per_action: int
    n_control_steps: int

    @property
    def control_start(self) -> float:
        """Time at which control starts."""
        return self.warmup_steps * self.dt

    @property
    def control_dt(self) -> float:
        """Time between two actions."""
        return self.steps_per_action * self.dt


#: How the actuation ``u(x)`` enters: ``+ u`` or ``+ u y``.
ACTUATIONS = ("additive", "bilinear")

#: Attributes every PDE sets (in ``__init__`` or on the class), checked at construction.
REQUIRED_ATTRIBUTES = (
    "grid",
    "parameters",
    "timeline",
    "actuators",
    "sensor_indices",
    "action_scale",
    "blowup_bound",
)


class _CheckedAtConstruction(abc.ABCMeta):
    """Runs ``validate()`` right after ``__init__``: a PDE that lacks an attribute fails where
    it is built, naming the attribute, not deep inside a solver."""

    def __call__(cls, *args: Any, **kwargs: Any):
        pde = super().__call__(*args, **kwargs)
        pde.validate()
        return pde


class ParametricPDE(abc.ABC, metaclass=_CheckedAtConstruction):
    """A controlled parametric PDE on a periodic grid (see the module docstring).

    Subclasses set the required attributes below (in ``__init__`` or on the class) and
    implement ``linear_symbol`` and ``initial_condition``; everything else has a default. The
    instance is checked when it is built (:meth:`validate`); :func:`sparsepolicy.envs.check_pde`
    also runs it.

    Attributes:
        name: Identifier of the dynamics in cache keys (default: the class's module and
            qualified name, so two PDEs never share cached transients).
        grid: The periodic grid, 1-D or 2-D (fields are flat arrays of ``grid.n_points``).
        parameters: The parameter space of ``mu``.
        timeline: The episode time line.
        actuators: Actuator shapes ``(Na, Nx)``; ``u = (action_scale * a) @ actuators``.
        sensor_indices: Grid indices of the point sensors, ``(Ns,)``.
        action_scale: Physical amplitude of a normalised action ``a = 1``.
        blowup_bound: A state with ``max |y|`` above this (or non-finite) ends the episode.
        alpha: Weight of the action cost in the reward ``-(c1 + alpha c2)`` (default 0.1).
        forcing_is_increment: If true, the actuation is an increment added once per solver step
            (amplitude ``u / dt`` in continuous time, as in controlgym); otherwise a rate.
        actuation: ``"additive"`` (default, the term ``+ u``) or ``"bilinear"`` (``+ u y``: the
            control scales the state where it acts, so a positive state stays positive). A
            bilinear actuation needs a reaction flux (``flux_symbol`` all ones): the solvers
            evaluate ``s (flux(y) + (u / s) y)`` as one pointwise term.
        polynomial_flux: The flux as polynomial coefficients ``(c0, c1, ...)`` of
            ``flux(y) = c0 + c1 y + c2 y^2 + c3 y^3`` (degree <= 3; KS: ``(0, 0, 1)``); then
            ``flux`` needs no code and CNAB2 runs its fused compiled kernel
            (:mod:`sparsepolicy.envs.kernels`) instead of the generic torch path.
        solvers: The solver names this PDE supports (default: ``("exact",)`` for a linear PDE,
            ``("cnab2", "etdrk4")`` with a flux; the flux solvers need a forcing rate).
        default_solver: The one the environments use (default: the first of ``solvers``).
        solver_substeps: Sub-steps per solver step of the flux solvers (default ``None``: each
            solver's own, CNAB2 15 and ETDRK4 4); the sub-step control still refines a step
            where the state moves fast.
        presets: Training presets, preset name -> config fields, which the experiments merge
            over their generic ones (:mod:`sparsepolicy.experiments.presets`).
        auto: What the config's ``"auto"`` values mean for this PDE (``time_limit``,
            ``prune_selection``, ``reproduce_prune_terms``, ``local_window``), over the
            experiments' generic ones.
    """

    name: str
    grid: PeriodicGrid
    parameters: ParameterSpace
    timeline: Timeline
    actuators: np.ndarray
    sensor_indices: np.ndarray
    action_scale: float
    blowup_bound: float
    alpha: float = 0.1
    forcing_is_increment: bool = False
    actuation: str = "additive"
    polynomial_flux: tuple[float, ...] | None = None
    solver_substeps: int | None = None
    presets: ClassVar[Mapping[str, Mapping[str, Any]]] = {}
    auto: ClassVar[Mapping[str, Any]] = {}

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if "name" not in cls.__dict__:
            cls.name = f"{cls.__module__}.{cls.__qualname__}"

    @property
    def has_nonlinearity(self) -> bool:
        """Whether the PDE gives its nonlinear term whole (:meth:`nonlinearity`)."""
        return type(self).nonlinearity is not ParametricPDE.nonlinearity

    @property
    def is_linear(self) -> bool:
        """Whether the PDE has no nonlinear term (no ``polynomial_flux``, :meth:`flux` or
        :meth:`nonlinearity`)."""
        return (
            self.polynomial_flux is None
            and type(self).flux is ParametricPDE.flux
            and not self.has_nonlinearity
        )

    @property
    def solvers(self) -> tuple[str, ...]:
        return ("exact",) if self.is_linear else ("cnab2", "etdrk4")

    @property
    def default_solver(self) -> str:
        return self.solvers[0]

    def validate(self) -> None:
        """Check the required attributes, their types and shapes.

        Raises:
            TypeError: A required attribute is missing (named) or of the wrong type.
            ValueError: Shapes or values that cannot work (named).
        """
        cls = type(self).__name__
        missing = [a for a in REQUIRED_ATTRIBUTES if not hasattr(self, a)]
        if missing:
            raise TypeError(f"{cls} must set {missing} (see ParametricPDE's attributes)")
        for attribute, kind in (
            ("grid", (PeriodicGrid, PeriodicGrid2D)),
            ("parameters", (ParameterSpace,)),
            ("timeline", (Timeline,)),
        ):
            if not isinstance(getattr(self, attribute), kind):
                names = " or ".join(k.__name__ for k in kind)
                raise TypeError(f"{cls}.{attribute} must be a {names}")
        nx = self.grid.n_points
        actuators = np.asarray(self.actuators)
        if actuators.ndim != 2 or actuators.shape[1] != nx or actuators.shape[0] < 1:
            raise ValueError(
                f"{cls}.actuators must have shape (n_actuators >= 1, n_points={nx}); got "
                f"{actuators.shape}"
            )
        if not np.all(np.isfinite(actuators)):
            raise ValueError(f"{cls}.actuators must be finite")
        sensors = np.asarray(self.sensor_indices)
        if sensors.ndim != 1 or len(sensors) < 1 or sensors.dtype.kind not in "iu":
            raise ValueError(f"{cls}.sensor_indices must be a 1-D integer array, got {sensors!r}")
        if sensors.min() < 0 or sensors.max() >= nx:
            raise ValueError(f"{cls}.sensor_indices must lie in [0, {nx}); got {sensors}")
        for attribute in ("action_scale", "blowup_bound"):
            value = getattr(self, attribute)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0):
                raise ValueError(f"{cls}.{attribute} must be a finite number > 0; got {value!r}")
        if not (isinstance(self.alpha, (int, float)) and self.alpha >= 0):
            raise ValueError(f"{cls}.alpha must be a number >= 0; got {self.alpha!r}")
        if self.polynomial_flux is not None:
            c = self.polynomial_flux
            if not (
                isinstance(c, tuple)
                and 1 <= len(c) <= 4
                and all(isinstance(v, (int, float)) and np.isfinite(v) for v in c)
            ):
                raise ValueError(
                    f"{cls}.polynomial_flux must be a tuple of 1 to 4 finite coefficients "
                    f"(c0, c1, c2, c3); got {c!r}"
                )
        steps = self.solver_substeps
        if steps is not None and not (isinstance(steps, int) and steps >= 1):
            raise ValueError(
                f"{cls}.solver_substeps must be None or an integer >= 1; got {steps!r}"
            )
        if not self.is_linear and self.forcing_is_increment:
            raise ValueError(
                f"{cls}: the flux solvers integrate the actuation as a rate; a PDE with a flux "
                "cannot set forcing_is_increment"
            )
        if self.actuation not in ACTUATIONS:
            raise ValueError(
                f"{cls}.actuation must be one of {list(ACTUATIONS)}; got {self.actuation!r}"
            )
        if self.has_nonlinearity and (
            self.polynomial_flux is not None or type(self).flux is not ParametricPDE.flux
        ):
            raise ValueError(
                f"{cls}: give the nonlinear term either as a flux (polynomial_flux or flux) or "
                "whole (nonlinearity), not both"
            )
        if self.actuation == "bilinear" and (
            self.is_linear or self.has_nonlinearity or not np.all(np.asarray(self.flux_symbol) == 1)
        ):
            raise ValueError(
                f"{cls}: a bilinear actuation needs a reaction flux (polynomial_flux or flux, "
                "with flux_symbol all ones), which the solvers evaluate together with u y"
            )
        if self.default_solver not in self.solvers:
            raise ValueError(
                f"{cls}.default_solver {self.default_solver!r} is not one of its solvers "
                f"{list(self.solvers)}"
            )

    @property
    def n_actuators(self) -> int:
        return self.actuators.shape[0]

    @property
    def n_sensors(self) -> int:
        return self.sensor_indices.shape[0]

    @abc.abstractmethod
    def linear_symbol(self, mu: torch.Tensor) -> torch.Tensor:
        """Diagonal linear operator in Fourier space.

        Args:
            mu: Physical parameters ``(B, P)``, float64.

        Returns:
            ``(B, n_modes)`` or, if it does not depend on ``mu``, ``(1, n_modes)``; real or complex.
        """

    def flux(self, y: torch.Tensor) -> torch.Tensor | None:
        """Pointwise flux ``f(y)`` of the nonlinearity ``G F[f(y)]`` (``-d/dx f(y)`` by default);
        ``polynomial_flux`` evaluated if it is set, ``None`` for a linear PDE."""
        if self.polynomial_flux is None:
            return None
        # Horner from the top coefficient, as the fused kernel, without the steps that cannot
        # change a finite value (a product by 1, a sum with 0): KS's y^2 is one product, where
        # a plain Horner took seven operations, half of a differentiable solver step's.
        coefficients = list(self.polynomial_flux)
        while len(coefficients) > 1 and coefficients[-1] == 0:
            coefficients.pop()
        *lower, top = coefficients
        if not lower:
            return torch.full_like(y, top)
        out = y if top == 1 else top * y
        for k, c in enumerate(reversed(lower)):
            if k:
                out = out * y
            if c != 0:
                out = out + c
        return out

    @property
    def flux_symbol(self) -> np.ndarray:
        """Spectral multiplier ``G(k)`` of the flux term, ``N = G * F[flux(y)]``, ``(n_modes,)``.

        Default ``-i k`` (the conservative ``-d/dx flux``), with the Nyquist wavenumber zeroed
        because an odd derivative cannot act on the real Nyquist mode of a real signal; on a
        2-D grid, which has no one direction, 1 (a reaction).
        """
        if self.grid.ndim == 2:
            return np.ones(self.grid.n_modes, dtype=np.complex128)
        k = self.grid.wavenumbers.copy()
        k[-1] = 0.0
        return -1j * k

    def nonlinearity(self, Y: torch.Tensor, y: torch.Tensor) -> torch.Tensor | None:
        """The whole nonlinear term ``N(y)`` in Fourier space, for a PDE whose nonlinearity is
        no pointwise flux (it then leaves ``polynomial_flux`` and :meth:`flux` unset; the
        solvers take ``G = 1`` and ``s = 1``). Not overridden by default.

        Args:
            Y: Spectral states ``(B, n_modes)``, complex128.
            y: The same states in physical space, ``(B, n_points)``, float64.

        Returns:
            ``(B, n_modes)`` complex128.
        """
        return None

    def advection_speed(self, Y: torch.Tensor, y: torch.Tensor) -> torch.Tensor | None:
        """Per row, the largest speed at which the nonlinear term carries the state, ``(B,)``:
        the flux solvers refine their sub-steps when ``speed * k_max * h`` exceeds their
        ``cfl_max``. Default ``None``: ``max |y|``, right for a Burgers-type flux; a
        :meth:`nonlinearity` says better (2-D flow: ``max |velocity|``)."""
        return None

    def flux_scale(self, mu: torch.Tensor) -> torch.Tensor | None:
        """Per-row factor ``s(mu)`` of the flux term, ``N = s(mu) G F[flux(y)]``, ``(B, 1)``
        (Fisher-KPP's rate ``r`` in ``r y (1 - y)``); ``None`` (the default) for 1."""
        return None

    def parametric_forcing(self, mu: torch.Tensor) -> torch.Tensor | None:
        """Spectral forcing ``f(k; mu)`` that does not depend on the action, ``(B, n_modes)``."""
        return None

    @abc.abstractmethod
    def initial_condition(self, rng: np.random.Generator) -> np.ndarray:
        """Draw the state at ``t = 0``, shape ``(n_points,)`` (flat in 2-D), from the env's
        generator."""

    def local_parameters(self) -> LocalParameters:
        """The parameter as it acts at each actuator, for a shared local law
        (:meth:`local_layout`). Default: every parameter as it is (CDR's ``nu, c, r``); a PDE
        whose parameter acts differently in different places says how (KS: the forcing
        ``mu cos(4 pi x / 22)`` at the actuator, as ``fc`` and ``fs``)."""
        p, na = self.parameters.dim, self.n_actuators
        names = tuple(self.parameters.names)
        return LocalParameters(np.tile(np.eye(p), (na, 1, 1)), names, names)

    def local_layout(self, window: int) -> LocalLayout:
        """Per actuator, the ``window`` nearest sensors and the local parameter features: what
        a law shared by every actuator sees (see :func:`sparsepolicy.envs.local_layout`)."""
        return local_layout(self, window)

    def reward_bound(self) -> float:
        """Largest per-step cost a non-blown-up state can have: ``bound^2 + alpha * scale^2``.

        The blow-up penalty is this times the number of control steps left, so ending an
        episode early by blowing up never pays.
        """
        return self.blowup_bound**2 + self.alpha * self.action_scale**2
