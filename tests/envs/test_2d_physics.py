"""The 2-D PDEs against known answers: single Fourier modes decay exactly, 2-D KS's mean
balance, the laminar Kolmogorov flow is stationary and stable below / unstable above its
critical Reynolds number (from the linearised operator's spectrum, computed here), the
kinetic-energy budget, the solvers' time order, and batch independence."""

import numpy as np
import pytest
import torch

from sparsepolicy.envs import (
    CNAB2,
    ETDRK4,
    KolmogorovFlow,
    KuramotoSivashinsky2D,
    PeriodicGrid2D,
    build_control,
    linear_modes,
)

KS2D, KOLMOGOROV = KuramotoSivashinsky2D(), KolmogorovFlow()


def spectrum(pde, field: np.ndarray) -> torch.Tensor:
    return pde.grid.forward(torch.as_tensor(np.atleast_2d(field)))


def advance(pde, solver, field, mu, n_steps):
    """``n_steps`` solver steps of the uncontrolled PDE from ``field`` (flat) at ``mu``."""
    mu = torch.as_tensor(np.atleast_2d(mu), dtype=torch.float64)
    Y = spectrum(pde, field)
    forcing = pde.parametric_forcing(mu)
    forcing = torch.zeros_like(Y) if forcing is None else forcing.expand_as(Y)
    return solver.advance(Y, pde.linear_symbol(mu), forcing, n_steps)


def test_the_2d_grid_transforms_are_the_real_2d_fft_and_its_derivatives_exact():
    grid = PeriodicGrid2D(nx=16, ny=8, length_x=4.0, length_y=2.0)
    x, y = grid.coordinates
    field = np.sin(2 * np.pi * 3 * x / 4.0) * np.cos(2 * np.pi * 2 * y / 2.0)
    F = grid.forward(torch.as_tensor(field[None]))
    assert F.shape == (1, grid.n_modes) == (1, 8 * 9)
    np.testing.assert_allclose(grid.inverse(F)[0].numpy(), field, atol=1e-14)
    kx, ky = grid.wavevectors
    dx = grid.inverse(torch.as_tensor(1j * kx) * F)[0].numpy()
    exact = 2 * np.pi * 3 / 4.0 * np.cos(2 * np.pi * 3 * x / 4.0) * np.cos(2 * np.pi * 2 * y / 2.0)
    np.testing.assert_allclose(dx, exact, atol=1e-12)
    np.testing.assert_allclose(grid.laplacian.max(), 0.0)


@pytest.mark.parametrize("solver_class", [CNAB2, ETDRK4])
def test_a_shear_mode_of_the_departure_decays_exactly_at_any_amplitude(solver_class):
    # w' = A cos(m y) has no x dependence: neither the laminar flow nor itself advects it, so
    # it decays as exp(-m^2 t / Re), whatever A (the nonlinear terms vanish identically)
    pde = KOLMOGOROV
    _, y = pde.grid.coordinates
    m, amplitude, re = 3, 2.5, 40.0
    _, w = advance(pde, solver_class(pde), amplitude * np.cos(m * y), [re], 8)
    t = 8 * pde.timeline.dt
    exact = amplitude * np.exp(-(m**2) * t / re) * np.cos(m * y)
    np.testing.assert_allclose(w[0].numpy(), exact, rtol=0, atol=1e-6 * amplitude)


@pytest.mark.parametrize("solver_class", [CNAB2, ETDRK4])
def test_a_small_ks2d_mode_grows_or_decays_at_its_linear_rate(solver_class):
    # at amplitude 1e-8 |grad y|^2 / 2 is 1e-16: the mode follows exp((k^2 - k^4) t), to
    # Crank-Nicolson's rational approximation of exp (ETDRK4 integrates it exactly)
    pde = KS2D
    x, y = pde.grid.coordinates
    k = 2 * np.pi / pde.grid.length_x
    for mx, my in ((1, 0), (1, 1), (2, 1)):
        field = 1e-8 * np.cos(k * (mx * x + my * y))
        _, out = advance(pde, solver_class(pde), field, [0.0], 10)
        k2 = k**2 * (mx**2 + my**2)
        exact = field * np.exp((k2 - k2**2) * 10 * pde.timeline.dt)
        tolerance = (1e-5 if solver_class is CNAB2 else 1e-9) * np.abs(exact).max()
        np.testing.assert_allclose(out[0].numpy(), exact, rtol=0, atol=tolerance)


class KS2DWithMean(KuramotoSivashinsky2D):
    """The full 2-D KS equation: the mean of |grad y|^2 / 2 kept."""

    def __init__(self):
        super().__init__()
        self.name = "ks2d-with-mean"
        self._mask = self._mask.clone()
        self._mask[0, 0] = 1.0


def test_the_ks2d_state_is_the_full_equations_fluctuation_and_its_mean_obeys_the_balance():
    full, free = KS2DWithMean(), KS2D
    control = build_control(free, 1, mu=(0.1,), max_episode_steps=1)
    control.reset(np.arange(1), [np.random.default_rng(0)])  # a state on the attractor
    mu = torch.tensor([[0.1]], dtype=torch.float64)
    forcing = full.parametric_forcing(mu)
    solver_full, solver_free = CNAB2(full), CNAB2(free)
    Yf = Ym = control.Y
    means, drift = [0.0], []

    def mean_drift(Y):
        gx, gy = full.grid.inverse(full._ikx * Y), full.grid.inverse(full._iky * Y)
        return -0.5 * float((gx**2 + gy**2).mean())

    drift.append(mean_drift(Yf))
    for _ in range(100):  # 10 time units
        Yf, yf = solver_full.advance(Yf, full.linear_symbol(mu), forcing, 1)
        Ym, ym = solver_free.advance(Ym, free.linear_symbol(mu), forcing, 1)
        means.append(float(yf.mean()))
        drift.append(mean_drift(Yf))
    # the same fluctuation; the mean-free state keeps mean 0
    np.testing.assert_allclose((yf - yf.mean()).numpy(), ym.numpy(), atol=1e-9)
    assert abs(float(ym.mean())) < 1e-12
    # d mean / dt = -mean(|grad y|^2) / 2 (the forcing has zero mean): integrated in time by
    # the trapezoidal rule, whose error is O(dt^2) against the drift's own variation
    dt = full.timeline.dt
    integrated = np.concatenate([[0.0], np.cumsum(0.5 * dt * (np.add(drift[1:], drift[:-1])))])
    np.testing.assert_allclose(means, integrated, rtol=2e-3, atol=1e-3)
    assert means[-1] < -10.0  # the drift is real: the full state's mean falls without end


def test_the_mean_zero_jets_keep_the_2d_states_mean_at_zero_under_any_action():
    for pde in (KS2D, KOLMOGOROV):
        np.testing.assert_allclose(pde.actuators.mean(axis=1), 0.0, atol=1e-15)
        control = build_control(pde, 2, max_episode_steps=5)
        rngs = [np.random.default_rng(i) for i in range(2)]
        control.reset(np.arange(2), rngs)
        actions = np.random.default_rng(3).uniform(-1, 1, (5, 2, pde.n_actuators))
        for a in actions:
            *_, info = control.step(np.arange(2), a, rngs)
            assert np.abs(info["state"].mean(axis=1)).max() < 1e-12


def test_the_laminar_kolmogorov_flow_is_an_exact_steady_state():
    # in full variables: nu lap w_L + F = 0 and U_L . grad w_L = 0
    pde, n = KOLMOGOROV, KOLMOGOROV.forcing_wavenumber
    _, y = pde.grid.coordinates
    w_laminar = -n * np.cos(n * y)
    for re in (20.0, 95.0):
        lap = pde.grid.inverse(torch.as_tensor(pde.grid.laplacian) * spectrum(pde, w_laminar))
        forcing = -(n**3 / re) * np.cos(n * y)
        np.testing.assert_allclose(lap[0].numpy() / re + forcing, 0.0, atol=1e-12)
    # in the solver's variables: the departure 0 stays exactly 0, the action 0 for a whole episode
    control = build_control(pde, 1, mu=(60.0,), max_episode_steps=20)
    rng = [np.random.default_rng(0)]
    control.reset(np.arange(1), rng)
    control.Y = torch.zeros_like(control.Y)
    control.y = torch.zeros_like(control.y)
    for _ in range(20):
        *_, info = control.step(np.arange(1), np.zeros((1, pde.n_actuators)), rng)
    assert np.abs(info["state"]).max() == 0.0


def laminar_growth_rate(re: float, n: int = 4, n_ky: int = 30, modes=None) -> float:
    """Largest growth rate of a perturbation of the laminar flow ``sin(n y)`` on the 2 pi torus,
    from the linearised vorticity operator in Fourier space: ``exp(i (a x + m y))`` couples to
    ``m +- n`` through the laminar flow (``-U_L d/dx w'`` and ``-v' d/dy w_L``). ``modes``: the
    ``(a, m mod n)`` classes searched (default: ``a`` in 1, 2, 3, every class)."""
    best = -np.inf
    modes = [(a, r) for a in (1, 2, 3) for r in range(n)] if modes is None else modes
    for a, residue in modes:
        m = residue + n * np.arange(-n_ky, n_ky + 1)
        k2 = a**2 + m**2.0
        A = np.diag(-k2 / re).astype(complex)
        for j in range(len(m)):
            for jj, sign in ((j - 1, 1.0), (j + 1, -1.0)):
                if 0 <= jj < len(m):
                    A[j, jj] += sign * (-a / 2.0 + a * n**2 / (2.0 * k2[jj]))
        best = max(best, float(np.linalg.eigvals(A).real.max()))
    return best


def critical_reynolds() -> float:
    lo, hi = 4.0, 10.0
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if laminar_growth_rate(mid) < 0 else (lo, mid)
    return 0.5 * (lo + hi)


def test_the_laminar_flow_is_stable_below_and_unstable_above_its_critical_reynolds_number():
    pde = KOLMOGOROV
    re_c = critical_reynolds()
    assert 6.0 < re_c < 6.5  # Chandler & Kerswell's 9.9 in their units: Re = Re_CK^2 / 16
    x, y = pde.grid.coordinates
    # every residue class of y-wavenumbers mod 4 at x-wavenumber 1 and 2
    perturbation = 1e-14 * sum(
        np.cos(a * x + m * y + 0.3 * m) for a in (1, 2) for m in (0, 1, 2, 3, -1)
    )
    solver = CNAB2(pde)
    # the growth rate over 15 time units after a transient of 30, still far from saturation
    transient, window = 120, 60
    for re in (0.8 * re_c, 1.5 * re_c, 3.0 * re_c):
        _, w_start = advance(pde, solver, perturbation, [re], transient)
        _, w = advance(pde, solver, w_start[0].numpy(), [re], window)
        measured = np.log(np.linalg.norm(w[0].numpy()) / np.linalg.norm(w_start[0].numpy()))
        measured /= window * pde.timeline.dt
        rate = laminar_growth_rate(re)
        assert np.sign(measured) == np.sign(rate), (re, measured, rate)
        if rate > 0:  # the unstable mode dominates: its rate
            assert measured == pytest.approx(rate, rel=0.02)


def energy_budget(pde, Y, re):
    """Kinetic energy of the full flow, energy injection by the body force and dissipation,
    all per unit area."""
    n = pde.forcing_wavenumber
    u, v = pde.velocity(Y)
    _, y = pde.grid.coordinates
    u_full = torch.as_tensor(np.sin(n * y)) + u[0]
    w_full = torch.as_tensor(-n * np.cos(n * y)) + pde.grid.inverse(Y)[0]
    energy = 0.5 * float((u_full**2 + v[0] ** 2).mean())
    injection = float((u_full * torch.as_tensor(n**2 / re * np.sin(n * y))).mean())
    dissipation = float((w_full**2).mean()) / re
    return energy, injection, dissipation


def test_the_kinetic_energy_budget_closes():
    # dE/dt = injection - dissipation at every instant (integrated over 100 solver steps), and
    # on average over a long window injection = dissipation
    pde, re = KOLMOGOROV, 60.0
    control = build_control(pde, 1, mu=(re,), max_episode_steps=400)
    rng = [np.random.default_rng(0)]
    control.reset(np.arange(1), rng)
    Y = control.Y
    solver = control.solver
    L = pde.linear_symbol(torch.tensor([[re]], dtype=torch.float64))
    zero = torch.zeros_like(Y)
    energies, net, injections, dissipations = [], [], [], []
    for _ in range(400):
        e, i, d = energy_budget(pde, Y, re)
        energies.append(e)
        net.append(i - d)
        injections.append(i)
        dissipations.append(d)
        Y, _ = solver.advance(Y, L, zero, 1)
    dt = pde.timeline.dt
    change = energies[100] - energies[0]
    trapezoid = dt * (0.5 * net[0] + sum(net[1:100]) + 0.5 * net[100])
    assert change == pytest.approx(trapezoid, rel=0.02, abs=0.02 * dt * sum(dissipations[:100]))
    assert np.mean(injections) == pytest.approx(np.mean(dissipations), rel=0.03)


@pytest.mark.parametrize(
    ("solver_class", "order", "pde"),
    [(CNAB2, 2, KS2D), (ETDRK4, 4, KS2D), (CNAB2, 2, KOLMOGOROV), (ETDRK4, 4, KOLMOGOROV)],
)
def test_the_2d_solvers_converge_at_their_order_in_time(solver_class, order, pde):
    mu = pde.parameters.test_points["interpolation"]
    y0 = pde.initial_condition(np.random.default_rng(0)) * (20.0 if pde is KS2D else 3.0)
    # the coarsest sub-step in the asymptotic range: h = 0.025 / 0.0125 (KS), 0.03 / 0.06
    # (Kolmogorov)
    coarse = {(CNAB2, KS2D): 4, (ETDRK4, KS2D): 8, (CNAB2, KOLMOGOROV): 8}
    coarse = coarse.get((solver_class, pde), 4)

    def run(substeps):
        solver = solver_class(pde, substeps=substeps, cfl_max=1e9)  # no adaptive refinement
        return advance(pde, solver, y0, mu, 4)[1][0].numpy()

    reference = run(coarse * 32)
    errors = [np.abs(run(coarse * 2**j) - reference).max() for j in range(3)]
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    # measured orders: CNAB2 2.0; ETDRK4 3.7 (KS, still rising), 4.0 (Kolmogorov)
    assert np.all(np.log2(ratios) > order - 0.4), (errors, ratios)


def test_a_row_does_not_depend_on_its_batch():
    for pde in (KS2D, KOLMOGOROV):
        mus = np.array([pde.parameters.test_points[k] for k in ("interpolation", "extrapolation")])
        fields = np.stack([pde.initial_condition(np.random.default_rng(s)) * 10 for s in (0, 1)])
        for solver in (CNAB2(pde), ETDRK4(pde)):
            Y = spectrum(pde, fields)
            mu = torch.as_tensor(mus)
            forcing = pde.parametric_forcing(mu)
            forcing = torch.zeros_like(Y) if forcing is None else forcing.expand_as(Y).clone()
            _, together = solver.advance(Y, pde.linear_symbol(mu), forcing, 3)
            _, alone = solver.advance(Y[1:], pde.linear_symbol(mu[1:]), forcing[1:], 3)
            assert torch.equal(together[1:], alone), type(pde).__name__


def test_a_2d_initial_condition_given_as_an_image_is_named_with_the_fix():
    from sparsepolicy.envs import definition_failures

    class Image(KolmogorovFlow):
        def initial_condition(self, rng):
            return super().initial_condition(rng).reshape(self.grid.shape)

    (failure,) = definition_failures(Image())
    assert failure == (
        "initial_condition(rng) must have shape (1024,); got (32, 32) (fields are flat on a "
        "2-D grid: return field.ravel())"
    )


def test_the_4x4_torques_cannot_see_or_reach_the_fastest_laminar_instability():
    # The laminar flow's fastest unstable modes have x-wavenumber 2 and y-wavenumbers 4 j.
    # The half turn about every torque centre is a symmetry of the laminar flow (they sit at
    # y = pi / 4 + k pi / 2), and one such mode is odd under all of them: 0 at every sensor,
    # orthogonal to every (turn-symmetric) torque. The 8 x 8 lattice (spacing pi / 4) sees it.
    fastest = laminar_growth_rate(45.0, modes=[(2, 0)])
    assert fastest == pytest.approx(laminar_growth_rate(45.0), abs=1e-12)
    modes = linear_modes(KOLMOGOROV, [45.0])
    assert modes.growth_rates.max() == pytest.approx(fastest, rel=0.01)
    assert modes.fastest_hidden == pytest.approx(fastest, rel=0.01)
    assert modes.unseen.sum() == modes.unreached.sum() > 0
    finer = linear_modes(KolmogorovFlow(per_side=8), [45.0])
    assert finer.growth_rates.max() == pytest.approx(fastest, rel=0.01)
    assert not finer.hidden.any()
