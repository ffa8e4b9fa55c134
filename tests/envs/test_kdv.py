"""KdV against known answers: the soliton travels at its speed unchanged, mass and energy are
invariants; and ETDRK4's coefficient functions for complex symbols."""

import numpy as np
import pytest
import torch

from sparsepolicy.envs import ETDRK4, KortewegDeVries, check_pde
from sparsepolicy.envs.solvers import _phi_functions

KDV = KortewegDeVries()


def soliton(x: np.ndarray, c: float, delta: float, shift: float) -> np.ndarray:
    """``(c / 2) sech^2(sqrt(c / delta) (x - shift) / 2)`` on the periodic domain."""
    d = (x - shift + 16.0) % 32.0 - 16.0
    return 0.5 * c / np.cosh(0.5 * np.sqrt(c / delta) * d) ** 2


def advance(y0: np.ndarray, delta: list[float], steps: int) -> np.ndarray:
    mu = torch.tensor([[d] for d in delta], dtype=torch.float64)
    Y = torch.fft.rfft(torch.as_tensor(y0))
    _, y = ETDRK4(KDV).advance(Y, KDV.linear_symbol(mu), torch.zeros_like(Y), steps)
    return y.numpy()


def test_solitons_travel_at_their_speed_unchanged():
    # (speed c, dispersion delta), narrow enough (width 2 sqrt(delta / c) <= 2.3) that the
    # periodic images of the tails are below the tolerance
    x, cases = KDV.grid.x, [(1.0, 1.0), (2.0, 2.5), (1.5, 1.0)]
    y0 = np.stack([soliton(x, c, d, 8.0) for c, d in cases])
    y = advance(y0, [d for _, d in cases], steps=200)  # t = 10
    for row, (c, d) in zip(y, cases, strict=True):
        assert np.max(np.abs(row - soliton(x, c, d, 8.0 + 10.0 * c))) < 5e-6 * c


def test_mass_and_energy_are_invariants():
    rng = np.random.default_rng(4)
    y0 = np.stack([KDV.initial_condition(rng) for _ in range(3)])  # two solitons colliding
    y = advance(y0, [1.0, 2.0, 3.0], steps=400)  # t = 20
    np.testing.assert_allclose(y.sum(axis=1), y0.sum(axis=1), rtol=1e-12)
    # ETDRK4 is not symplectic: the energy drifts by its truncation error, 3e-6 here
    np.testing.assert_allclose((y**2).sum(axis=1), (y0**2).sum(axis=1), rtol=1e-5)


def test_etdrk4_coefficients_of_a_complex_symbol_equal_the_direct_formulas():
    # where the direct formulas are accurate (|z| ~ 1): the contour must circle complex z whole
    z = torch.tensor([0.5j, 2 + 3j, -4 + 6j, 6j, -1 + 0.1j], dtype=torch.complex128)
    e = torch.exp(z)
    direct = (
        (torch.exp(z / 2) - 1) / z,
        (-4 - z + e * (4 - 3 * z + z**2)) / z**3,
        (2 + z + e * (z - 2)) / z**3,
        (-4 - 3 * z - z**2 + e * (4 - z)) / z**3,
    )
    for contour, exact in zip(_phi_functions(z), direct, strict=True):
        assert torch.max(torch.abs(contour - exact)) < 1e-11


def test_check_pde_passes():
    check_pde(KDV)


def test_kdv_takes_the_torch_path_with_etdrk4_by_default():
    assert KDV.default_solver == "etdrk4" and not KDV.is_linear
    assert torch.is_complex(KDV.linear_symbol(torch.tensor([[1.0]], dtype=torch.float64)))
    assert pytest.approx(KDV.action_scale) == 0.25


def test_the_coefficients_of_a_symbol_per_row_are_built_once_per_level_not_per_step():
    # ETDRK4's contour integrals cost more than a step: rows on different sub-step levels
    # slice the batch's cached coefficients instead of rebuilding them from their rows
    built = []

    class Counting(ETDRK4):
        def _build(self, L, level, flux_scale):
            built.append(level)
            return super()._build(L, level, flux_scale)

    solver, x = Counting(KDV), KDV.grid.x
    y0 = np.stack([soliton(x, c, 1.0, 8.0) for c in (1.0, 1.5, 40.0)])  # the last on level > 0
    assert len(set(solver.levels(np.abs(y0).max(axis=1)))) > 1
    mu = torch.tensor([[1.0], [2.0], [3.0]], dtype=torch.float64)
    L, Y = KDV.linear_symbol(mu), torch.fft.rfft(torch.as_tensor(y0))
    solver.advance(Y, L, torch.zeros_like(Y), 6)
    assert len(built) == len(set(built)) >= 2  # each level's coefficients built once
