"""The KS solvers against known physics (SPEC section 2)."""

import copy

import numpy as np
import pytest
import torch

from sparsepolicy.envs import CNAB2, ETDRK4, KuramotoSivashinsky
from sparsepolicy.envs.reference import ReferenceKS
from sparsepolicy.envs.solvers import make_solver

PDE = KuramotoSivashinsky()
K = PDE.grid.wavenumbers.copy()
K[-1] = 0.0


def unforced(batch: int) -> torch.Tensor:
    return torch.zeros(batch, PDE.grid.n_modes, dtype=torch.complex128)


def random_states(batch: int, seed: int) -> torch.Tensor:
    """Zero-mean smooth random states (the env's ``initial_condition="random"``), spectral."""
    rng = np.random.default_rng(seed)
    pde = KuramotoSivashinsky(initial_condition="random")
    y0 = np.stack([pde.initial_condition(rng) for _ in range(batch)])
    return torch.fft.rfft(torch.as_tensor(y0))


def attractor_states(batch: int, seed: int, solver=None) -> torch.Tensor:
    solver = solver or CNAB2(PDE)
    Y, _ = solver.advance(
        random_states(batch, seed), PDE.linear_symbol(None), unforced(batch), 1000
    )
    return Y


def test_energy_balance_and_attractor_amplitude():
    # d/dt <y^2>/2 = <y_x^2> - <y_xx^2> (the flux term is energy neutral): over a long run on the
    # attractor the production by anti-diffusion balances the hyperviscous dissipation.
    solver, batch = CNAB2(PDE), 8
    Y = attractor_states(batch, seed=1, solver=solver)
    production, dissipation, energy = [], [], []
    for _ in range(3000):  # 300 time units per row, 8 rows
        Y, y = solver.advance(Y, PDE.linear_symbol(None), unforced(batch), 1)
        y_x = torch.fft.irfft(1j * torch.as_tensor(K) * Y, n=64)
        y_xx = torch.fft.irfft(-torch.as_tensor(K**2) * Y, n=64)
        production.append(torch.mean(y_x**2).item())
        dissipation.append(torch.mean(y_xx**2).item())
        energy.append(torch.mean(y**2).item())
    p, d = np.mean(production), np.mean(dissipation)
    assert abs(p - d) / p < 0.03, (p, d)
    assert 1.2 < np.mean(energy) < 1.6, np.mean(energy)


def test_energy_balance_short():
    # The same balance, instantaneous: d/dt <y^2>/2 = <y_x^2> - <y_xx^2> along a trajectory.
    solver = CNAB2(PDE)
    Y = attractor_states(2, seed=2, solver=solver)
    kt = torch.as_tensor(K)
    energies, rates = [], []
    for _ in range(200):
        Y, y = solver.advance(Y, PDE.linear_symbol(None), unforced(2), 1)
        energies.append(0.5 * torch.mean(y**2, dim=1))
        y_x = torch.fft.irfft(1j * kt * Y, n=64)
        y_xx = torch.fft.irfft(-(kt**2) * Y, n=64)
        rates.append(torch.mean(y_x**2, dim=1) - torch.mean(y_xx**2, dim=1))
    e, r = torch.stack(energies).numpy(), torch.stack(rates).numpy()
    de_dt = (e[2:] - e[:-2]) / (2 * 0.1)
    scale = np.max(np.abs(r))
    assert np.max(np.abs(de_dt - r[1:-1])) < 0.05 * scale


@pytest.mark.parametrize("solver_cls", [CNAB2, ETDRK4])
def test_quarter_shift_maps_mu_to_minus_mu(solver_cls):
    # cos(4 pi (x + L/4) / L) = -cos(4 pi x / L): y(x + L/4) solves the problem at -mu.
    solver = solver_cls(PDE)
    Y0 = random_states(1, seed=3)
    shift = torch.exp(1j * torch.as_tensor(PDE.grid.wavenumbers) * (PDE.grid.length / 4))
    Y0_shifted = Y0 * shift  # y(x + L/4) in Fourier space (a 16-point roll, exact on the grid)
    mu = torch.tensor([[0.2]], dtype=torch.float64)
    _, y = solver.advance(Y0, PDE.linear_symbol(mu), PDE.parametric_forcing(mu), 100)
    _, y_s = solver.advance(Y0_shifted, PDE.linear_symbol(-mu), PDE.parametric_forcing(-mu), 100)
    np.testing.assert_allclose(torch.roll(y, -16, dims=1).numpy(), y_s.numpy(), atol=1e-9)
    # and the symmetry is not trivially satisfied: the same shift with the same mu differs
    _, y_wrong = solver.advance(Y0_shifted, PDE.linear_symbol(mu), PDE.parametric_forcing(mu), 100)
    assert np.max(np.abs(torch.roll(y, -16, dims=1).numpy() - y_wrong.numpy())) > 1e-2


@pytest.mark.parametrize("solver_cls", [CNAB2, ETDRK4])
@pytest.mark.parametrize("mode", [1, 2, 3, 4])
def test_linear_growth_rate_of_small_modes(solver_cls, mode):
    solver = solver_cls(PDE)
    Y0 = unforced(1)
    Y0[0, mode] = 1e-9 * PDE.grid.n_points
    Y, _ = solver.advance(Y0, PDE.linear_symbol(None), unforced(1), 50)
    rate = np.log(abs(Y[0, mode].item()) / abs(Y0[0, mode].item())) / 5.0
    k = K[mode]
    assert rate == pytest.approx(k**2 - k**4, rel=1e-5, abs=1e-7)


def test_etdrk4_converges_at_fourth_order():
    Y0 = attractor_states(1, seed=4)
    L = PDE.linear_symbol(None)

    def solve(substeps):  # no CFL refinement: the step really is dt / substeps
        Y, _ = ETDRK4(PDE, substeps=substeps, cfl_max=np.inf).advance(Y0, L, unforced(1), 20)
        return Y

    reference = solve(128)
    errors = [torch.max(torch.abs(solve(n) - reference)).item() for n in (2, 4, 8, 16)]
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    # pre-asymptotic at h = 0.05, then approaching 4 as h -> 0
    assert np.all(np.diff(orders) > -0.05) and np.all(orders[-2:] > 3.6), (errors, orders)
    assert np.all(orders < 4.5), (errors, orders)


def test_a_pde_s_own_substeps_set_the_step_and_cnab2_converges_at_second_order():
    """``solver_substeps`` (a field model takes fewer than KS's 15) are the flux solvers'
    sub-steps; CNAB2 is second order in them, its AB2 history restarting every step."""
    Y0 = attractor_states(1, seed=4)
    L = PDE.linear_symbol(None)

    def solve(substeps):
        pde = copy.copy(PDE)
        pde.solver_substeps = substeps
        assert make_solver("etdrk4", pde, pde.solvers).substeps == substeps
        solver = make_solver("cnab2", pde, pde.solvers)
        assert solver.substeps == substeps
        return solver.advance(Y0, L, unforced(1), 20)[0]

    assert make_solver("cnab2", PDE, PDE.solvers).substeps == 15  # the solver's own
    reference = solve(256)
    errors = [torch.max(torch.abs(solve(n) - reference)).item() for n in (4, 8, 16, 32)]
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(np.abs(orders - 2) < 0.3), (errors, orders)


def test_etdrk4_agrees_with_cnab2_on_short_horizon():
    Y0 = attractor_states(2, seed=5)
    mu = torch.tensor([[0.1], [-0.2]], dtype=torch.float64)
    forcing = PDE.parametric_forcing(mu)
    _, y_cn = CNAB2(PDE).advance(Y0, PDE.linear_symbol(mu), forcing, 50)
    _, y_etd = ETDRK4(PDE).advance(Y0, PDE.linear_symbol(mu), forcing, 50)
    _, y_fine = ETDRK4(PDE, substeps=32).advance(Y0, PDE.linear_symbol(mu), forcing, 50)
    scale = torch.max(torch.abs(y_fine)).item()
    assert torch.max(torch.abs(y_cn - y_etd)).item() < 1e-4 * scale
    # etdrk4 at its default step is the more accurate of the two
    assert torch.max(torch.abs(y_etd - y_fine)) < torch.max(torch.abs(y_cn - y_fine))


def test_batched_solver_matches_the_plain_reference_scheme():
    # SPEC: an oracle built from the authors' scheme agrees within 1e-4 in the state over the
    # first 500 control steps and 1e-3 relative in the reward over the episode.
    import gymnasium as gym

    mu = 0.121
    ref = ReferenceKS(mu)
    y_ref = ref.initial_state()
    env = gym.make("sparsepolicy/KuramotoSivashinsky-v0", mu=mu)
    obs, info = env.reset(seed=0)
    assert np.max(np.abs(info["state"] - y_ref)) < 1e-10
    rng = np.random.default_rng(0)
    ret_ref = ret = 0.0
    for step in range(1000):
        action = np.clip(-0.5 * obs[:8] + 0.1 * rng.normal(size=8), -1, 1).astype(np.float32)
        y_ref, r_ref = ref.step(y_ref, action.astype(np.float64))
        obs, r, *_, info = env.step(action)
        ret_ref, ret = ret_ref + r_ref, ret + r
        if step < 500:
            assert np.max(np.abs(info["state"] - y_ref)) < 1e-4, step
    assert abs(ret - ret_ref) < 1e-3 * abs(ret_ref)


class GenericFluxKS(KuramotoSivashinsky):
    """KS with its flux as code, not as polynomial data: CNAB2 takes its generic torch path."""

    polynomial_flux = None

    def flux(self, y):
        return y * y


def test_fused_kernel_equals_the_generic_torch_path():
    fused, generic = CNAB2(PDE), CNAB2(GenericFluxKS())
    assert fused._plan is not None and generic._plan is None
    Y0 = attractor_states(3, seed=6)
    mu = torch.tensor([[0.2], [0.0], [-0.15]], dtype=torch.float64)
    forcing = PDE.parametric_forcing(mu) + torch.fft.rfft(torch.as_tensor(PDE.actuators[:3]))
    args = (PDE.linear_symbol(mu), forcing, 100)
    Y_f, y_f = fused.advance(Y0, *args)
    Y_g, y_g = generic.advance(Y0, *args)
    assert torch.max(torch.abs(y_f - y_g)).item() < 1e-11
    assert torch.max(torch.abs(Y_f - Y_g)).item() < 1e-9


def test_rows_at_different_refinement_levels_do_not_interact():
    solver = CNAB2(PDE)
    Y0 = attractor_states(2, seed=7)
    Y0[1, 0] += 50.0 * PDE.grid.n_points  # lift row 1 to mean 50: a finer level than row 0
    L, zero = PDE.linear_symbol(None), unforced(2)
    assert solver.levels(solver.peaks(Y0, solver.physical(Y0))).tolist() == [0, 2]
    _, together = solver.advance(Y0, L, zero, 5)
    _, alone_0 = solver.advance(Y0[:1], L, zero[:1], 5)
    _, alone_1 = solver.advance(Y0[1:], L, zero[1:], 5)
    assert torch.equal(together[0], alone_0[0]) and torch.equal(together[1], alone_1[0])
