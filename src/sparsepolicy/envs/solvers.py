"""Batched pseudo-spectral time steppers for :class:`~sparsepolicy.envs.pde.ParametricPDE`.

Every solver advances a batch of flat spectral states ``Y`` of shape ``(B, n_modes)`` (complex128,
the grid's real FFT, 1-D or 2-D: :mod:`sparsepolicy.envs.grid`) by
whole solver steps of length ``pde.timeline.dt`` with the forcing held constant, and returns the
new spectral and physical states. Rows never interact, so a row's result does not depend on the
batch it is computed in (tested bitwise): single and vector environments share these solvers.

Stability for every admissible action sequence (docs/environments.md): the KS mean mode
integrates the mean actuation undamped, so a saturated policy lifts ``mean(y)`` to about 50,
where the explicit advection step of the authors' scheme overflows. The flux solvers therefore
pick, per row and per solver step, the number of sub-steps from a CFL-like number
``max|y| * k_max * h``: the default count while it is below ``cfl_max`` (always, in the normal
regime, so the authors' scheme is reproduced exactly there), doubled as often as needed above it.
"""

from __future__ import annotations

import abc
import math

import numpy as np
import torch

from sparsepolicy.envs import kernels
from sparsepolicy.envs.pde import ParametricPDE

__all__ = ["CNAB2", "ETDRK4", "SOLVERS", "ExactLinear", "Solver", "make_solver", "operator_rows"]


class Solver(abc.ABC):
    """A batched time stepper bound to one PDE, on one torch device.

    Args:
        pde: The PDE.
        device: Where the states and coefficients live (``"cpu"``, ``"cuda"``, ...): every
            solver runs its torch path anywhere; CNAB2's compiled kernel only on the CPU.
    """

    name: str

    def __init__(self, pde: ParametricPDE, device: str | torch.device = "cpu"):
        self.pde = pde
        self.device = torch.device(device)
        self.dt = pde.timeline.dt
        self.grid = pde.grid
        self.n_points = pde.grid.n_points
        self._coefficients: dict[int, tuple] = {}

    @property
    def cache_key(self) -> tuple:
        """Identifies the solver and its settings (part of the transient cache key)."""
        return (self.name,)

    def physical(self, Y: torch.Tensor) -> torch.Tensor:
        """Physical state ``(B, n_points)`` of spectral states ``(B, n_modes)``."""
        return self.grid.inverse(Y)

    def differentiable(self) -> Solver:
        """This solver on a path of torch operations only, which autograd follows through
        :meth:`advance` (:mod:`sparsepolicy.envs.differentiable`): the solver itself, unless
        it runs a compiled kernel."""
        return self

    def _coefficients_for(
        self, L: torch.Tensor, level: int, flux_scale: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, ...]:
        """The level's coefficients (``_build``), cached by the identity of ``L`` and
        ``flux_scale``: callers never mutate them, and the env builds new ones when parameters
        change (at resets). A symbol per row is cached too: ETDRK4's contour integrals cost
        far more than a step."""
        hit = self._coefficients.get(level)
        if hit is not None and hit[0] is L and hit[1] is flux_scale:
            return hit[2]
        coefficients = self._build(L, level, flux_scale)
        self._coefficients[level] = (L, flux_scale, coefficients)
        return coefficients

    @abc.abstractmethod
    def _build(self, L, level, flux_scale) -> tuple[torch.Tensor, ...]:
        """The coefficients of one sub-step level for the symbol ``L`` (and flux scale)."""

    @abc.abstractmethod
    def advance(
        self,
        Y: torch.Tensor,
        L: torch.Tensor,
        forcing: torch.Tensor,
        n_steps: int,
        flux_scale: torch.Tensor | None = None,
        multiplier: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Advance ``n_steps`` solver steps with the forcing (and multiplier) held constant.

        Args:
            Y: Spectral states ``(B, n_modes)``, complex128.
            L: Linear symbol from ``pde.linear_symbol`` (``(B, n_modes)`` or ``(1, n_modes)``).
            forcing: Spectral forcing ``(B, n_modes)`` (rate, or increment per solver step if
                ``pde.forcing_is_increment``), parametric forcing included.
            n_steps: Number of solver steps.
            flux_scale: ``pde.flux_scale(mu)``, ``(B, 1)`` or ``(1, 1)``, or ``None`` (1).
            multiplier: Physical field ``w (B, Nx)`` that turns the pointwise term into
                ``flux(y) + w y`` (a bilinear actuation, flux solvers only), or ``None``.

        Returns:
            ``(Y, y)``: new spectral ``(B, n_modes)`` and physical ``(B, Nx)`` states.
        """


class _FluxSolver(Solver):
    """Shared machinery of the solvers for PDEs with a flux nonlinearity: adaptive sub-steps."""

    def __init__(
        self,
        pde: ParametricPDE,
        substeps: int,
        cfl_max: float,
        max_level: int = 8,
        device: str | torch.device = "cpu",
    ):
        super().__init__(pde, device)
        if pde.forcing_is_increment:
            raise ValueError(f"solver {self.name!r} needs a forcing rate, not an increment")
        if substeps < 1:
            raise ValueError(f"substeps must be >= 1; got {substeps}")
        if not cfl_max > 0:
            raise ValueError(f"cfl_max must be > 0; got {cfl_max}")
        self.substeps = substeps
        self.cfl_max = cfl_max
        self.max_level = max_level
        # A nonlinearity given whole carries its own G and s (pde.nonlinearity).
        symbol = np.ones(pde.grid.n_modes) if pde.has_nonlinearity else pde.flux_symbol
        self.G = torch.as_tensor(symbol, dtype=torch.complex128, device=self.device)
        self._rate = self._rate_coefficients(pde)
        if pde.actuation == "bilinear":  # the term u y adds its rate max |u|, whatever the state
            peak = float(np.max(np.sum(np.abs(pde.actuators), axis=0)))
            r0, r1, r2 = self._rate
            self._rate = (r0 + pde.action_scale * peak * self.dt / self.substeps, r1, r2)

    @property
    def cache_key(self) -> tuple:
        return (self.name, self.substeps, self.cfl_max)

    def peaks(self, Y: torch.Tensor, y: torch.Tensor) -> np.ndarray:
        """Per row, what the step control bounds: ``max |y|``, or the PDE's
        :meth:`~ParametricPDE.advection_speed` where it has one, ``(B,)``."""
        speed = self.pde.advection_speed(Y, y)
        peak = y.abs().amax(dim=1) if speed is None else speed
        return peak.detach().cpu().numpy()  # the row peaks only leave the device

    def levels(self, peak: np.ndarray) -> np.ndarray:
        """Sub-step refinement level per row: ``substeps * 2**level`` sub-steps, int ``(B,)``.

        Args:
            peak: Per row, ``max |y|`` or the advection speed (:meth:`peaks`), ``(B,)``.
        """
        peak = np.where(np.isfinite(peak), peak, 0.0)  # a blown-up row is caught by the env
        r0, r1, r2 = self._rate
        with np.errstate(over="ignore"):  # an overflowing rate is simply the top level
            cfl = r0 + peak * (r1 + peak * r2)  # Horner: no inf * 0 for a huge finite peak
        level = np.ceil(np.log2(np.maximum(cfl / self.cfl_max, 1.0)))
        return np.minimum(level, self.max_level).astype(np.int64)

    def _rate_coefficients(self, pde: ParametricPDE) -> tuple[float, float, float]:
        """``(r0, r1, r2)``: the nonlinear term's fastest rate times the sub-step, ``r0 + r1 p
        + r2 p^2`` for a state of peak ``p``: ``max|G| |flux'(y)|``, with ``|flux'| <= |c1| +
        2 |c2| p + 3 |c3| p^2`` for a polynomial flux (KS, Burgers: ``k_max p``; KdV's
        ``-3 i k (y^2)``: six times that; a reaction ``-y^3``: ``3 p^2``). A flux or a
        nonlinearity given as code is taken as advection-type, ``k_max p``, with ``p`` the
        PDE's advection speed where it gives one."""
        if pde.polynomial_flux is None:
            return (0.0, pde.grid.max_wavenumber * self.dt / self.substeps, 0.0)
        g = float(np.max(np.abs(pde.flux_symbol)))
        c = _flux_coefficients(pde.polynomial_flux)
        slopes = (abs(c[1]), 2 * abs(c[2]), 3 * abs(c[3]))
        r0, r1, r2 = (g * slope * self.dt / self.substeps if slope else 0.0 for slope in slopes)
        return r0, r1, r2

    def nonlinear(
        self, Y: torch.Tensor, y: torch.Tensor, multiplier: torch.Tensor | None
    ) -> torch.Tensor:
        """``F[flux(y) (+ w y)]`` without the symbol ``G`` (solvers fold ``G`` into their
        coefficients), or the PDE's whole :meth:`~ParametricPDE.nonlinearity`."""
        if self.pde.has_nonlinearity:
            return self.pde.nonlinearity(Y, y)
        flux = self.pde.flux(y)
        return self.grid.forward(flux if multiplier is None else flux + multiplier * y)

    def flux_symbol(self, flux_scale: torch.Tensor | None) -> torch.Tensor:
        """``s(mu) G``: ``(n_modes,)`` without a scale, else ``(B, n_modes)``."""
        return self.G if flux_scale is None else flux_scale * self.G

    def advance(self, Y, L, forcing, n_steps, flux_scale=None, multiplier=None):
        y = self.physical(Y)
        batch = Y.shape[0]
        for _ in range(n_steps):
            level = self.levels(self.peaks(Y, y))
            top = int(level.max()) if level.size else 0
            if top == 0:
                coefficients = self._coefficients_for(L, 0, flux_scale)
                Y, y = self._solver_step(Y, y, coefficients, forcing, multiplier, 0)
                continue
            Y, y = Y.clone(), y.clone()
            for lev in range(top + 1):
                rows = torch.as_tensor(np.flatnonzero(level == lev), device=Y.device)
                if rows.numel() == 0:
                    continue
                # the whole batch's coefficients (cached), then this level's rows of them
                coefficients = tuple(
                    c[rows] if c.ndim == 2 and c.shape[0] == batch > 1 else c
                    for c in self._coefficients_for(L, lev, flux_scale)
                )
                w = None if multiplier is None else multiplier[rows]
                Yr, yr = self._solver_step(Y[rows], y[rows], coefficients, forcing[rows], w, lev)
                Y[rows], y[rows] = Yr, yr
        return Y, y

    @abc.abstractmethod
    def _solver_step(
        self, Y, y, coefficients, forcing, multiplier, level
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """One solver step of ``dt`` with ``substeps * 2**level`` sub-steps, with the level's
        coefficients (``_build``) for these rows."""


class CNAB2(_FluxSolver):
    """Crank-Nicolson (linear part) / Adams-Bashforth 2 (flux), the authors' KS scheme.

    Per solver step ``dt``: ``substeps`` sub-steps of ``h = dt / substeps``; the forcing is
    explicit and held; the AB2 history restarts at every solver step (``N^{-1} = N^0``).

    For a PDE that declares a ``polynomial_flux`` and has a real linear symbol (shared or one
    per row) on a grid of ``2 * 2^p`` points, each solver step runs as one call of the fused
    compiled kernel :func:`~sparsepolicy.envs.kernels.cnab2_polynomial_step` (same arithmetic,
    tested against the torch path); otherwise (a complex symbol such as advection or
    dispersion, another flux, another grid, a device other than the CPU, or ``compiled=False``)
    the generic torch path below runs.
    """

    name = "cnab2"

    def __init__(
        self,
        pde: ParametricPDE,
        substeps: int = 15,
        cfl_max: float = 1.0,
        num_threads: int = 1,
        device: str | torch.device = "cpu",
        compiled: bool = True,
    ):
        super().__init__(pde, substeps, cfl_max, device=device)
        if int(num_threads) != num_threads or num_threads < 1:
            raise ValueError(f"num_threads must be an integer >= 1; got {num_threads}")
        self.num_threads = int(num_threads)
        n = pde.grid.n_points
        polynomial = pde.polynomial_flux is not None
        fusable = compiled and self.device.type == "cpu" and polynomial and pde.grid.ndim == 1
        self._plan = kernels.rfft_plan(n) if fusable and (n // 2) & (n // 2 - 1) == 0 else None
        self._flux = None if not polynomial else _flux_coefficients(pde.polynomial_flux)
        self._kernel_cache: dict[int, tuple[torch.Tensor, tuple[np.ndarray, ...]]] = {}

    def _build(self, L, level, flux_scale) -> tuple[torch.Tensor, ...]:
        h = self.dt / (self.substeps * 2**level)
        denominator = 1.0 - 0.5 * h * L
        A = (1.0 + 0.5 * h * L) / denominator
        B = h / denominator
        return A, B * self.flux_symbol(flux_scale), B

    def differentiable(self) -> CNAB2:
        """The same scheme on the torch path (``compiled=False``) where this one is fused."""
        if self._plan is None:
            return self
        return CNAB2(self.pde, self.substeps, self.cfl_max, device=self.device, compiled=False)

    def advance(self, Y, L, forcing, n_steps, flux_scale=None, multiplier=None):
        fused = self._plan is not None and not torch.is_complex(L)
        step = self._advance_fused if fused else super().advance
        return step(Y, L, forcing, n_steps, flux_scale, multiplier)

    def _solver_step(self, Y, y, coefficients, forcing, multiplier, level):
        A, BG, B = coefficients
        C = B * forcing
        F = self.nonlinear(Y, y, multiplier)
        F_prev = F
        for _ in range(self.substeps * 2**level):
            # Y <- A Y + h/(1 - h L/2) (G (3/2 N^n - 1/2 N^{n-1}) + f)
            Y = torch.addcmul(C, A, Y).addcmul_(BG, torch.lerp(F_prev, F, 1.5))
            y = self.physical(Y)
            F_prev, F = F, self.nonlinear(Y, y, multiplier)
        return Y, y

    def _kernel_coefficients(self, L, level, flux_scale) -> tuple[np.ndarray, ...]:
        """``(A, Bf, BGr, BGi)`` of a level as contiguous float64 arrays ``(n_modes, 1)``
        (shared by the rows) or ``(n_modes, B)`` (one per row)."""
        coefficients = self._coefficients_for(L, level, flux_scale)
        rows = max(c.shape[0] if c.ndim == 2 else 1 for c in coefficients)
        A, BG, B = (c.expand(rows, -1) for c in coefficients)
        return tuple(np.ascontiguousarray(c.numpy().T) for c in (A, B, BG.real, BG.imag))

    def _advance_fused(self, Y, L, forcing, n_steps, flux_scale, multiplier):
        """The same solver steps through the compiled kernel (states stored lanes-last)."""
        Xr, Xi = np.ascontiguousarray(Y.real.numpy().T), np.ascontiguousarray(Y.imag.numpy().T)
        Fr = np.ascontiguousarray(forcing.real.numpy().T)
        Fi = np.ascontiguousarray(forcing.imag.numpy().T)
        W = None if multiplier is None else np.ascontiguousarray(multiplier.numpy().T)
        y = np.empty((self.n_points, Y.shape[0]))
        level = self.levels(self.peaks(Y, self.physical(Y)))
        for step in range(n_steps):
            if step:
                level = self.levels(np.max(np.abs(y), axis=0))
            for lev in np.unique(level):
                lev = int(lev)
                hit = self._kernel_cache.get(lev)
                if hit is None or hit[0] is not L or hit[1] is not flux_scale:
                    coefficients = self._kernel_coefficients(L, lev, flux_scale)
                    self._kernel_cache[lev] = (L, flux_scale, coefficients)
                coefficients = self._kernel_cache[lev][2]
                n_sub, threads = self.substeps * 2**lev, self.num_threads
                if level.min() == level.max():  # every lane at this level: no gather
                    kernels.cnab2_polynomial_step(
                        Xr, Xi, Fr, Fi, *coefficients, self._flux, n_sub, y, self._plan, threads, W
                    )
                    continue
                cols = np.flatnonzero(level == lev)
                xr, xi, y_cols = Xr[:, cols], Xi[:, cols], np.empty((self.n_points, len(cols)))
                per_row = coefficients[0].shape[1] > 1
                kernels.cnab2_polynomial_step(
                    xr,
                    xi,
                    Fr[:, cols],
                    Fi[:, cols],
                    *(c[:, cols] if per_row else c for c in coefficients),
                    self._flux,
                    n_sub,
                    y_cols,
                    self._plan,
                    threads,
                    None if W is None else np.ascontiguousarray(W[:, cols]),
                )
                Xr[:, cols], Xi[:, cols], y[:, cols] = xr, xi, y_cols
        Y = torch.complex(torch.from_numpy(Xr.T.copy()), torch.from_numpy(Xi.T.copy()))
        return Y, torch.from_numpy(y.T.copy())


def operator_rows(tensor: torch.Tensor | None, rows: torch.Tensor) -> torch.Tensor | None:
    """The ``rows`` of a per-row operator (a symbol or a flux scale); a shared one (one row)
    or ``None`` as it is."""
    return tensor if tensor is None or tensor.shape[0] == 1 else tensor[rows]


def _flux_coefficients(coefficients) -> np.ndarray:
    """A polynomial flux's coefficients padded to the kernel's ``(c0, c1, c2, c3)``."""
    c = np.zeros(kernels.MAX_FLUX_DEGREE + 1)
    c[: len(coefficients)] = coefficients
    return c


def _phi_functions(z: torch.Tensor, n_contour: int = 64) -> tuple[torch.Tensor, ...]:
    """ETDRK4 coefficient functions by contour integrals (Kassam & Trefethen 2005).

    Args:
        z: ``h * L``, any shape, real or complex.

    Returns:
        ``(q, f1, f2, f3)`` divided by ``h`` (multiply by ``h`` to use), same shape as ``z``.

    The mean over a unit circle around each ``z``: for a real ``z`` the upper half circle and
    the real part (the functions are real on the real axis, so the halves are conjugate); for
    a complex ``z`` (advection, dispersion) the whole circle, with twice the points.
    """
    real = not torch.is_complex(z)
    n, arc = (n_contour, math.pi) if real else (2 * n_contour, 2 * math.pi)
    k = torch.arange(1, n + 1, dtype=torch.float64, device=z.device)
    roots = torch.exp(1j * arc * (k - 0.5) / n)
    r = z.to(torch.complex128).unsqueeze(-1) + roots
    er = torch.exp(r)
    q = torch.mean((torch.exp(r / 2) - 1) / r, dim=-1)
    f1 = torch.mean((-4 - r + er * (4 - 3 * r + r**2)) / r**3, dim=-1)
    f2 = torch.mean((2 + r + er * (r - 2)) / r**3, dim=-1)
    f3 = torch.mean((-4 - 3 * r - r**2 + er * (4 - r)) / r**3, dim=-1)
    out = (q, f1, f2, f3)
    return tuple(o.real for o in out) if real else out


class ETDRK4(_FluxSolver):
    """Exponential time differencing RK4 (Cox & Matthews; Kassam & Trefethen 2005).

    The stiff linear part is integrated exactly, so the step can be much longer than CNAB2's:
    ``substeps`` steps per solver step (default 4, ``h = 0.025`` for KS), 4th order in time.
    """

    name = "etdrk4"

    def __init__(
        self,
        pde: ParametricPDE,
        substeps: int = 4,
        cfl_max: float = 1.0,
        device: str | torch.device = "cpu",
    ):
        super().__init__(pde, substeps, cfl_max, device=device)

    def _build(self, L, level, flux_scale) -> tuple[torch.Tensor, ...]:
        h = self.dt / (self.substeps * 2**level)
        E, E2 = torch.exp(h * L), torch.exp(0.5 * h * L)
        q, f1, f2, f3 = (h * c for c in _phi_functions(h * L))
        G = self.flux_symbol(flux_scale)
        # The forcing is constant over the step: its coefficients are those of N without G.
        return E, E2, q * G, f1 * G, f2 * G, f3 * G, q, f1 + 4 * f2 + f3

    def _solver_step(self, Y, y, coefficients, forcing, multiplier, level):
        E, E2, qG, f1G, f2G, f3G, q, f_sum = coefficients
        forced_q = q * forcing
        forced_f = f_sum * forcing
        w = multiplier
        for _ in range(self.substeps * 2**level):
            Nv = self.nonlinear(Y, y, w)
            E2Y = E2 * Y  # shared by the first two stages
            a = E2Y + qG * Nv + forced_q
            Na = self.nonlinear(a, self.physical(a), w)
            b = E2Y + qG * Na + forced_q
            Nb = self.nonlinear(b, self.physical(b), w)
            c = E2 * a + qG * (2 * Nb - Nv) + forced_q
            Nc = self.nonlinear(c, self.physical(c), w)
            Y = E * Y + f1G * Nv + 2 * f2G * (Na + Nb) + f3G * Nc + forced_f
            y = self.physical(Y)
        return Y, y


class ExactLinear(Solver):
    """Exact propagation of a linear PDE: ``Y <- exp(L dt) Y + (forcing)`` per solver step.

    With ``pde.forcing_is_increment`` the forcing is added as an increment after the free
    propagation (controlgym's CDR); otherwise a constant rate is integrated exactly,
    ``(exp(L dt) - 1) / L * f``.
    """

    name = "exact"

    def __init__(self, pde: ParametricPDE, device: str | torch.device = "cpu"):
        super().__init__(pde, device)
        if not pde.is_linear:
            raise ValueError(f"solver 'exact' needs a linear PDE; {pde.name} has a flux")

    def _build(self, L, level, flux_scale) -> tuple[torch.Tensor, ...]:
        E = torch.exp(L * self.dt)
        if self.pde.forcing_is_increment:
            return (E, torch.ones_like(E))
        safe = torch.where(L == 0, torch.ones_like(L), L)
        return (
            E,
            torch.where(L == 0, torch.full_like(E, self.dt), torch.expm1(L * self.dt) / safe),
        )

    def advance(self, Y, L, forcing, n_steps, flux_scale=None, multiplier=None):
        if multiplier is not None:
            raise ValueError("solver 'exact' has no pointwise term for a multiplier")
        E, W = self._coefficients_for(L, 0)
        increment = W * forcing
        for _ in range(n_steps):
            Y = torch.addcmul(increment, E, Y)
        return Y, self.physical(Y)


SOLVERS: dict[str, type[Solver]] = {"cnab2": CNAB2, "etdrk4": ETDRK4, "exact": ExactLinear}


def make_solver(
    name: str,
    pde: ParametricPDE,
    allowed: tuple[str, ...],
    num_threads: int = 1,
    device: str | torch.device = "cpu",
) -> Solver:
    """Build the solver ``name`` for ``pde`` on ``device``; ``allowed`` lists the names this
    PDE supports.

    ``num_threads`` goes to solvers with a compiled parallel path (CNAB2's fused kernel); a
    flux solver takes the PDE's ``solver_substeps`` where it sets them.
    """
    if name not in allowed:
        raise ValueError(f"solver must be one of {list(allowed)} for {pde.name}; got {name!r}")
    if int(num_threads) != num_threads or num_threads < 1:
        raise ValueError(f"num_threads must be an integer >= 1; got {num_threads}")
    solver, options = SOLVERS[name], {"device": device}
    if issubclass(solver, _FluxSolver) and pde.solver_substeps is not None:
        options["substeps"] = pde.solver_substeps
    if solver is CNAB2:
        options["num_threads"] = num_threads
    return solver(pde, **options)
