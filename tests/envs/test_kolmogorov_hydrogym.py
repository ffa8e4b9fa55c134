"""Kolmogorov flow on HydroGym's configuration: the conversion of its Reynolds number to ours,
its modal actuators, what they can reach, and a solver that resolves the flow there."""

import numpy as np
import pytest
import torch
from tests.envs.test_2d_physics import advance, laminar_growth_rate

from sparsepolicy.envs import (
    CNAB2,
    ETDRK4,
    HYDROGYM_KOLMOGOROV_PARAMETERS,
    KS_PARAMETERS,
    KolmogorovFlow,
    linear_modes,
    pde_entry,
    reynolds_from_hydrogym,
)


def dimensional_growth_rate(amplitude: float, nu: float, n: int = 4, n_ky: int = 30) -> float:
    """The laminar flow ``amplitude * sin(n y)``'s fastest growth rate with viscosity ``nu``,
    in the units in which they are given (HydroGym's), from the same Fourier operator as
    ``laminar_growth_rate`` without scaling it to unit amplitude."""
    best = -np.inf
    for a in (1, 2, 3):
        for residue in range(n):
            m = residue + n * np.arange(-n_ky, n_ky + 1)
            k2 = a**2 + m**2.0
            A = np.diag(-nu * k2).astype(complex)
            for j in range(len(m)):
                for jj, sign in ((j - 1, 1.0), (j + 1, -1.0)):
                    if 0 <= jj < len(m):
                        A[j, jj] += sign * amplitude * (-a / 2.0 + a * n**2 / (2.0 * k2[jj]))
            best = max(best, float(np.linalg.eigvals(A).real.max()))
    return best


def test_hydrogym_reynolds_200_is_our_2500_by_the_laminar_instability_in_both_units():
    # HydroGym: forcing (sin 4y, 0) of unit amplitude, nu = 1 / 200, laminar amplitude
    # 200 / 16; its growth rate over that amplitude is ours at Re = (200 / 4)^2
    assert reynolds_from_hydrogym(200.0) == 2500.0
    amplitude = 200.0 / 16
    theirs = dimensional_growth_rate(amplitude, nu=1 / 200.0) / amplitude
    assert theirs > 0
    assert theirs == pytest.approx(laminar_growth_rate(2500.0), rel=1e-10)
    space = HYDROGYM_KOLMOGOROV_PARAMETERS
    assert space.test_points["interpolation"] == (2500.0,)
    assert space.train_high[0] < space.test_points["extrapolation"][0] <= space.high[0]


def test_a_modal_actuator_is_the_curl_of_a_streamwise_body_force():
    pde = KolmogorovFlow(n_points=32, modal_wavenumbers=(4, 5, 6, 7))
    assert pde.actuators.shape == (4, 32 * 32)
    _, y = pde.grid.coordinates
    _, ky = pde.grid.wavevectors
    for k, shape in zip((4, 5, 6, 7), pde.actuators, strict=True):
        force = torch.as_tensor(np.sin(k * y)[None])  # f = (sin(k y), 0)
        curl = -pde.grid.inverse(torch.as_tensor(1j * ky) * pde.grid.forward(force))[0]
        np.testing.assert_allclose(shape, curl.numpy(), atol=1e-12)
    # HydroGym's bound 0.5 of its unit forcing: half the laminar body force n^2 / Re at the
    # interpolation point
    assert pde.action_scale == pytest.approx(0.5 * 16 / 45.0)


def test_streamwise_forces_reach_none_of_the_laminar_instabilities():
    # x-independent forces act on the x-independent modes only, which the laminar flow does
    # not couple to the others and viscosity damps: every unstable mode is out of their reach
    modal = KolmogorovFlow(n_points=32, per_side=8, modal_wavenumbers=(4, 5, 6, 7))
    modes = linear_modes(modal, [45.0])
    assert modes.growth_rates.max() == pytest.approx(laminar_growth_rate(45.0), rel=0.01)
    assert modes.unreached.sum() == (modes.growth_rates > 0).sum() > 0
    assert not modes.unseen.any()  # the 8 x 8 sensors see them all


@pytest.mark.parametrize("per_side, hidden", [(8, True), (4, False)])
def test_the_8x8_lattice_sits_on_the_zeros_of_the_laminar_vorticity(per_side, hidden):
    # the laminar vorticity -4 cos(4 y) is the profile the turbulent flow lacks (the zero
    # action's c1, docs/environments.md). On 8 x 8 every torque and sensor sits on a zero of
    # cos(4 y): no torque pushes that mode (each is even about its centre, the mode odd) and
    # no sensor reads it, so only viscosity rebuilds it. On 4 x 4 they sit on its extrema
    # (its wide torques push it weakly: their Gaussian's factor at |k| = 4 is 0.007).
    flow = KolmogorovFlow(n_points=32, per_side=per_side)
    _, y = flow.grid.coordinates
    profile = np.cos(4 * y)
    pushes = np.abs(flow.actuators @ profile).max() / np.abs(flow.actuators).sum(axis=1).max()
    reads = np.abs(profile[flow.sensor_indices]).max()
    assert (pushes < 1e-12 and reads < 1e-12) == hidden
    assert hidden or (pushes > 1e-3 and reads == pytest.approx(1.0))


def test_bad_hydrogym_configurations_are_named():
    with pytest.raises(ValueError, match=r"parameters must be of \('Re',\) alone"):
        KolmogorovFlow(parameters=KS_PARAMETERS)
    with pytest.raises(ValueError, match=r"modal_wavenumbers must be integers in \[1, 10\)"):
        KolmogorovFlow(n_points=32, modal_wavenumbers=(4, 11))
    with pytest.raises(ValueError, match="modal_amplitude must be > 0"):
        KolmogorovFlow(modal_wavenumbers=(4,), modal_amplitude=0.0)


def top_shell_enstrophy(pde, state: np.ndarray) -> float:
    """The share of the departure's enstrophy in ``|k| >= 16`` (of 21 kept on 64 x 64)."""
    Y = pde.grid.forward(torch.as_tensor(state))
    kx, ky = pde.grid.wavevectors
    power = Y.abs().numpy() ** 2 * np.where(kx > 0, 2.0, 1.0)  # the half plane's mirror
    return float((power * (kx**2 + ky**2 >= 16**2)).sum() / power.sum())


def test_the_hydrogym_configuration_steps_with_a_solver_that_resolves_it():
    entry = pde_entry("kolmogorov-hydrogym")
    assert entry.pde.default_solver == "etdrk4"
    # from the default family's small departure (the HydroGym start's warm-up is 2,500 steps)
    pde = KolmogorovFlow(n_points=64, per_side=8, parameters=HYDROGYM_KOLMOGOROV_PARAMETERS)
    start = pde.initial_condition(np.random.default_rng(0))
    shares = {}
    for solver in (ETDRK4(pde), CNAB2(pde)):
        _, state = advance(pde, solver, start, [2500.0], 440)
        shares[solver.name] = top_shell_enstrophy(pde, state.numpy())
    # CNAB2 at its CFL bound piles the enstrophy up at the grid scale there (80%)
    assert shares["etdrk4"] < 1e-2 < 0.1 < shares["cnab2"]


def test_the_hydrogym_start_is_its_initial_state_in_our_units_warmed_up_for_50_of_its_units():
    pde = pde_entry("kolmogorov-hydrogym").pde
    x, y = pde.grid.coordinates
    laminar = -4 * np.cos(4 * y)
    whole = pde.initial_condition(np.random.default_rng(0)) + laminar
    u0 = 200.0 / 16  # HydroGym's laminar amplitude at its Re = 200
    np.testing.assert_allclose(whole, (np.cos(y) - np.sin(x)) / u0, atol=1e-14)
    assert pde.timeline.warmup_steps * pde.timeline.dt == 50 * u0
