"""Burgers, Allen-Cahn and Fisher-KPP against known answers: Cole-Hopf, second order in time,
the tanh interface, the free-energy decay, linear growth rates, the front speed; and the fused
kernel with a symbol and a flux scale per row and a cubic flux against the generic torch
path."""

import numpy as np
import pytest
import torch

from sparsepolicy.envs import (
    CNAB2,
    AllenCahn,
    Burgers,
    FisherKPP,
    PeriodicGrid,
    check_pde,
)

BURGERS, ALLEN_CAHN, FISHER_KPP = Burgers(), AllenCahn(), FisherKPP()


def advance(solver, pde, y0: np.ndarray, mu: np.ndarray, steps: int) -> np.ndarray:
    """Uncontrolled, unforced states ``(B, Nx)`` after ``steps`` solver steps."""
    mu = torch.as_tensor(mu, dtype=torch.float64)
    Y = torch.fft.rfft(torch.as_tensor(y0))
    forcing = torch.zeros_like(Y)
    _, y = solver.advance(Y, pde.linear_symbol(mu), forcing, steps, pde.flux_scale(mu))
    return y.numpy()


def cole_hopf(nu: np.ndarray, t: float, x: np.ndarray, c: float = 1.5) -> np.ndarray:
    """``y = -2 nu phi_x / phi``, ``phi = c + exp(-nu t) cos x`` solving ``phi_t = nu phi_xx``."""
    decay = np.exp(-nu[:, None] * t)
    return 2 * nu[:, None] * decay * np.sin(x) / (c + decay * np.cos(x))


def test_a_large_burgers_row_takes_more_sub_steps_than_the_others():
    levels = CNAB2(BURGERS).levels(np.array([0.2, 1.0, 4.0, 25.0]))
    assert levels.tolist() == [0, 0, 0, 2]


def test_burgers_follows_the_cole_hopf_solution():
    nu = np.array([0.08, 0.14, 0.2])
    x = BURGERS.grid.x
    mu = np.stack([nu, np.zeros(3)], axis=1)  # a = 0: the unforced equation
    y = advance(CNAB2(BURGERS), BURGERS, cole_hopf(nu, 0.0, x), mu, steps=40)  # t = 2
    assert np.max(np.abs(y - cole_hopf(nu, 2.0, x))) < 2e-6


def test_burgers_time_stepping_is_second_order():
    nu, x = np.array([0.1]), BURGERS.grid.x
    mu, y0, exact = [[0.1, 0.0]], cole_hopf(nu, 0.0, x, c=1.2), cole_hopf(nu, 1.0, x, c=1.2)
    errors = [
        np.max(np.abs(advance(CNAB2(BURGERS, substeps=s), BURGERS, y0, mu, 20) - exact))
        for s in (1, 2, 4)
    ]
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all((orders > 1.8) & (orders < 2.2)), (errors, orders)


class TorchPathBurgers(Burgers):
    polynomial_flux = None

    def flux(self, y):
        return y * y


class TorchPathAllenCahn(AllenCahn):
    polynomial_flux = None

    def flux(self, y):
        return -(y * y * y)


class TorchPathFisherKPP(FisherKPP):
    polynomial_flux = None

    def flux(self, y):
        return -(y * y)


@pytest.mark.parametrize(
    "fused_pde, torch_pde, mu, amplitudes",
    [
        # amplitudes far apart put the rows on different sub-step levels (the gathered path)
        (
            BURGERS,
            TorchPathBurgers(),
            [[0.05, 0.0], [0.12, 0.4], [0.08, 0.9], [0.25, 1.0]],
            (0.2, 1.0, 4.0, 25.0),
        ),
        (ALLEN_CAHN, TorchPathAllenCahn(), [[0.2], [0.33], [0.6], [0.45]], (0.1, 0.5, 1.0, 2.0)),
        (
            FISHER_KPP,
            TorchPathFisherKPP(),
            [[0.05, 1.2], [0.1, 0.3], [0.5, 0.2], [0.3, 0.9]],
            (0.1, 0.3, 0.6, 1.0),
        ),
    ],
    ids=["burgers", "allen-cahn", "fisher-kpp"],
)
def test_fused_kernel_with_a_symbol_per_row_equals_the_torch_path(
    fused_pde, torch_pde, mu, amplitudes
):
    fused, generic = CNAB2(fused_pde), CNAB2(torch_pde)
    assert fused._plan is not None and generic._plan is None
    x = fused_pde.grid.x
    y0 = np.stack([a * np.sin(x + a) + 0.3 * np.cos(3 * x) for a in amplitudes])
    mu = np.asarray(mu)
    a = advance(fused, fused_pde, y0, mu, steps=10)
    b = advance(generic, torch_pde, y0, mu, steps=10)
    assert np.all(np.isfinite(a))
    assert np.max(np.abs(a - b)) <= 1e-10 * max(1.0, np.max(np.abs(b)))
    # a row's result does not depend on the batch it is computed in
    alone = advance(fused, fused_pde, y0[2:3], mu[2:3], steps=10)
    assert np.array_equal(alone[0], a[2])


def kink_pair(eps: float, x: np.ndarray, length: float) -> np.ndarray:
    width = np.sqrt(2.0) * eps
    return np.tanh((x - length / 4) / width) * np.tanh((3 * length / 4 - x) / width)


def test_allen_cahn_tanh_interfaces_are_stationary_with_width_sqrt2_eps():
    eps, grid = 0.2, ALLEN_CAHN.grid
    y0 = kink_pair(eps, grid.x, grid.length)[None, :]
    y = advance(CNAB2(ALLEN_CAHN), ALLEN_CAHN, y0, [[eps]], steps=100)[0]  # t = 5
    assert np.max(np.abs(y - y0[0])) < 2e-3
    # the slope at the interface is 1 / (sqrt(2) eps) (spectral derivative)
    k = grid.wavenumbers
    slope = np.fft.irfft(1j * k * np.fft.rfft(y), n=grid.n_points)
    at = grid.n_points // 4  # x = L / 4 lies on the grid
    assert slope[at] == pytest.approx(1 / (np.sqrt(2) * eps), rel=2e-2)


def free_energy(y: np.ndarray, eps: float, grid) -> float:
    y_x = np.fft.irfft(1j * grid.wavenumbers * np.fft.rfft(y), n=grid.n_points)
    return float(np.sum(eps**2 * y_x**2 / 2 + (1 - y**2) ** 2 / 4) * grid.dx)


def test_allen_cahn_free_energy_never_increases():
    grid, solver, eps = ALLEN_CAHN.grid, CNAB2(ALLEN_CAHN), 0.3
    rng = np.random.default_rng(3)
    y = np.stack([ALLEN_CAHN.initial_condition(rng) for _ in range(1)])
    energies = [free_energy(y[0], eps, grid)]
    for _ in range(200):  # through spinodal decomposition into +-1 domains
        y = advance(solver, ALLEN_CAHN, y, [[eps]], steps=1)
        energies.append(free_energy(y[0], eps, grid))
    assert np.all(np.diff(energies) <= 1e-12 * energies[0])
    assert energies[-1] < 0.5 * energies[0]
    assert np.max(np.abs(y)) == pytest.approx(1.0, abs=0.05)  # separated into +-1 domains


@pytest.mark.parametrize("mode", [1, 2, 4])
def test_allen_cahn_small_modes_grow_at_the_linear_rate(mode):
    eps, grid = 0.3, ALLEN_CAHN.grid
    y0 = 1e-7 * np.cos(mode * grid.x)[None, :]
    y = advance(CNAB2(ALLEN_CAHN), ALLEN_CAHN, y0, [[eps]], steps=20)  # t = 1
    rate = 1.0 - eps**2 * mode**2
    assert np.max(np.abs(y)) / 1e-7 == pytest.approx(np.exp(rate * 1.0), rel=1e-6)


class LongFisherKPP(FisherKPP):
    """Fisher-KPP on a domain long enough for fronts to travel 40 time units."""

    def __init__(self):
        super().__init__()
        self.grid = PeriodicGrid(n_points=512, length=128.0)
        self._k2 = torch.as_tensor(self.grid.wavenumbers**2)[None, :]
        self.actuators, self.sensor_indices = np.zeros((1, 512)), np.array([0])


def right_front(y: np.ndarray, x: np.ndarray, dx: float) -> float:
    """Where ``y`` falls through 1/2 right of the centre, linearly interpolated."""
    i = np.flatnonzero((y[:-1] >= 0.5) & (y[1:] < 0.5) & (x[:-1] > 64))[0]
    return x[i] + (y[i] - 0.5) / (y[i] - y[i + 1]) * dx


def test_fisher_kpp_fronts_travel_at_2_sqrt_d_r_with_bramsons_delay():
    pde = LongFisherKPP()
    x, dx, solver = pde.grid.x, pde.grid.dx, CNAB2(pde)
    mu = np.array([[0.2, 0.5], [0.4, 0.3]])  # fronts of width sqrt(D / r) ~ 0.6, 1.2
    y = np.tile(0.5 * (1 - np.tanh((np.abs(x - 64) - 4) / 0.5)), (2, 1))  # a patch of 1
    fronts = []
    for _ in range(2):  # t = 20, then t = 40
        y = advance(solver, pde, y, mu, steps=400)
        fronts.append([right_front(row, x, dx) for row in y])
    speed = (np.array(fronts[1]) - np.array(fronts[0])) / 20.0
    D, r = mu.T
    # the pulled front lags 2 sqrt(D r) t by (3 / (2 lambda)) log t, lambda = sqrt(r / D)
    bramson = 2 * np.sqrt(D * r) - 3 / (2 * np.sqrt(r / D)) * np.log(40 / 20) / 20
    np.testing.assert_allclose(speed, bramson, rtol=0.025)
    assert np.all(speed < 2 * np.sqrt(D * r))


@pytest.mark.parametrize("mode", [0, 1, 3])
def test_fisher_kpp_small_modes_grow_at_r_minus_d_k2(mode):
    D, r, grid = 0.2, 0.5, FISHER_KPP.grid
    k = 2 * np.pi * mode / grid.length
    y0 = 1e-7 * np.cos(k * grid.x)[None, :]
    y = advance(CNAB2(FISHER_KPP), FISHER_KPP, y0, [[D, r]], steps=20)  # t = 1
    assert np.max(np.abs(y)) / 1e-7 == pytest.approx(np.exp(r - D * k**2), rel=1e-5)


@pytest.mark.parametrize("pde", [BURGERS, ALLEN_CAHN, FISHER_KPP], ids=lambda p: p.name)
def test_check_pde_passes(pde):
    check_pde(pde)


@pytest.mark.parametrize("pde", [BURGERS, ALLEN_CAHN, FISHER_KPP], ids=lambda p: p.name)
def test_a_state_on_its_way_to_blowing_up_gets_the_top_level_not_an_error(pde):
    # a finite state far beyond any bound, as a finite-time blow-up passes through it
    y = np.stack([np.full(pde.grid.n_points, 1e200), np.zeros(pde.grid.n_points)])
    solver = CNAB2(pde)
    assert solver.levels(np.abs(y).max(axis=1)).tolist() == [solver.max_level, 0]


def test_a_blowing_up_state_is_observed_as_finite_float32():
    # on its way to -inf a state passes values float32 cannot hold (the cast would make inf,
    # and the replay buffer's 0 * inf a NaN target): they, inf and NaN all read as 0
    from sparsepolicy.envs.env import build_control

    control = build_control(FisherKPP(), 1)
    rng = [np.random.default_rng(0)]
    control.reset(np.arange(1), rng, [[0.3, 0.9]])
    y = np.linspace(-1.0, 1.0, 64)[None, :].copy()
    y[0, FISHER_KPP.sensor_indices[:3]] = (-1e39, np.inf, np.nan)
    obs = control._observe(np.arange(1), y, rng)
    assert obs.dtype == np.float32 and np.all(np.isfinite(obs))
    assert obs[0, :3].tolist() == [0.0, 0.0, 0.0]
    assert obs[0, 3] == np.float32(y[0, FISHER_KPP.sensor_indices[3]])
