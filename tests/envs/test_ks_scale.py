"""KS on larger domains with the paper's resolution and actuator density (L = 44 / 128 points /
16 actuators, L = 88 / 256 / 32, L = 176 / 512 / 64, L = 352 / 1024 / 128): the layout,
extensive chaos (the attractor's energy density and its production-dissipation balance,
fluctuations shrinking with the domain), the L/4 shift symmetry, the exact mean balance and
stability under saturated actions."""

import numpy as np
import pytest
import torch

from sparsepolicy.envs import CNAB2, KuramotoSivashinsky, make_vec, pde_entry

SIZES = [(44.0, 128, 16), (88.0, 256, 32), (176.0, 512, 64), (352.0, 1024, 128)]
NAMES = {44.0: "ks-44", 88.0: "ks-88", 176.0: "ks-176", 352.0: "ks-352"}
IDS = [NAMES[size[0]] for size in SIZES]


def ks(length, n_points, n_actuators, initial_condition="box"):
    return KuramotoSivashinsky(initial_condition, length, n_points, n_actuators)


@pytest.mark.parametrize("size", SIZES, ids=IDS)
def test_the_larger_domains_are_registered_with_the_papers_density(size):
    name = NAMES[size[0]]
    entry = pde_entry(name)
    pde = entry.pde
    length, n_points, n_actuators = size
    assert (pde.grid.length, pde.grid.n_points, pde.n_actuators) == size
    assert entry.env_id == f"sparsepolicy/KuramotoSivashinsky-L{int(length)}-v0"
    assert pde.sensor_indices.tolist() == [4 + 8 * i for i in range(n_actuators)]
    assert pde.grid.dx == KuramotoSivashinsky().grid.dx
    assert pde.name != "ks"  # its own transients in the cache
    assert entry.auto["time_limit"] == "bootstrap"  # KS's measured defaults carry over
    y0 = pde.initial_condition(np.random.default_rng(0))
    assert np.flatnonzero(y0).tolist() == list(range(n_points // 16, 45 * n_points // 64))


def attractor(pde, steps, batch=8, seed=1):
    """Energy density, production and dissipation along ``steps`` solver steps after 100
    time units of transient, from random smooth states."""
    rng = np.random.default_rng(seed)
    random = KuramotoSivashinsky("random", pde.grid.length, pde.grid.n_points, pde.n_actuators)
    Y = torch.fft.rfft(
        torch.as_tensor(np.stack([random.initial_condition(rng) for _ in range(batch)]))
    )
    solver, L = CNAB2(pde), pde.linear_symbol(None)
    zero = torch.zeros_like(Y)
    Y, _ = solver.advance(Y, L, zero, 1000)
    k = torch.as_tensor(
        np.where(np.arange(pde.grid.n_modes) == pde.grid.n_modes - 1, 0.0, pde.grid.wavenumbers)
    )
    energy, production, dissipation = [], [], []
    for _ in range(steps):
        Y, y = solver.advance(Y, L, zero, 1)
        energy.append(torch.mean(y**2).item())
        production.append(torch.mean(torch.fft.irfft(1j * k * Y, n=pde.grid.n_points) ** 2).item())
        dissipation.append(
            torch.mean(torch.fft.irfft(-(k**2) * Y, n=pde.grid.n_points) ** 2).item()
        )
    return np.array(energy), np.mean(production), np.mean(dissipation)


def test_chaos_is_extensive_energy_density_and_balance_on_every_size():
    # the attractor's energy density tends to a constant as L grows (measured 1.43, 1.63,
    # 1.71, 1.74, 1.73 for L = 22 to 352) and its fluctuations shrink (more independent
    # cells: std 0.151, 0.103, 0.063, 0.056, 0.033)
    spreads = []
    for size in [(22.0, 64, 8), *SIZES]:
        energy, production, dissipation = attractor(ks(*size), steps=1500)
        assert abs(production - dissipation) / production < 0.03, (size, production, dissipation)
        if size[0] > 22:
            assert 1.5 < energy.mean() < 1.9, (size, energy.mean())
        spreads.append(energy.std())
    assert spreads == sorted(spreads, reverse=True), spreads


@pytest.mark.parametrize("size", SIZES, ids=IDS)
def test_a_quarter_shift_maps_mu_to_minus_mu(size):
    pde = ks(*size)
    rng = np.random.default_rng(3)
    random = KuramotoSivashinsky("random", *size)
    y0 = np.stack([random.initial_condition(rng)])
    quarter = pde.grid.n_points // 4
    mu = torch.tensor([[0.2]], dtype=torch.float64)
    solver = CNAB2(pde)
    Y0 = torch.fft.rfft(torch.as_tensor(y0))
    Y0_shifted = torch.fft.rfft(torch.as_tensor(np.roll(y0, quarter, axis=1)))
    _, y = solver.advance(Y0, pde.linear_symbol(mu), pde.parametric_forcing(mu), 100)
    _, y_s = solver.advance(Y0_shifted, pde.linear_symbol(-mu), pde.parametric_forcing(-mu), 100)
    np.testing.assert_allclose(np.roll(y.numpy(), quarter, axis=1), y_s.numpy(), atol=1e-9)


@pytest.mark.parametrize("size", SIZES, ids=IDS)
def test_saturated_actions_stay_finite_and_the_mean_follows_the_actuation(size):
    length, n_points, n_actuators = size
    name = NAMES[length]
    env = make_vec(pde_entry(name).env_id, 2, mu=0.2, max_episode_steps=300)
    _, info = env.reset(seed=0)
    pde = env.pde
    mean0 = info["state"].mean(axis=1)
    signs = np.array([1.0, -1.0])
    mean_u = signs * np.mean(pde.actuators.sum(axis=0))  # d/dt mean(y) = mean(u)
    action = np.repeat(signs[:, None], n_actuators, axis=1).astype(np.float32)
    for step in range(1, 301):
        _, _, terminated, _, info = env.step(action)
        assert np.all(np.isfinite(info["state"])) and not terminated.any()
        expected = mean0 + step * pde.timeline.control_dt * mean_u
        np.testing.assert_allclose(info["state"].mean(axis=1), expected, atol=1e-9 * 20)
    assert np.all(np.abs(info["state"].mean(axis=1)) > 10)
