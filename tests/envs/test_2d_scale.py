"""2-D KS on twice the side (``ks2d-16x16``: L = 44, 64 x 64 points, 16 x 16 jets) at the 8 x 8
lattice's spacing and resolution: the layout a shared law reads is the same, and the flow is
the same extensive chaos (a positive Lyapunov exponent, an energy density near the smaller
domain's with smaller fluctuations)."""

import numpy as np
import pytest

from sparsepolicy.envs import leading_lyapunov_exponent, local_actor_layout, make_vec, pde_entry


def test_the_larger_lattice_is_registered_at_the_8x8_spacing_and_resolution():
    small, large = pde_entry("ks2d-8x8"), pde_entry("ks2d-16x16")
    assert large.env_id == "sparsepolicy/KuramotoSivashinsky2D-16x16-v0"
    s, g = small.pde, large.pde
    assert (g.grid.length_x, g.grid.nx, g.n_actuators) == (44.0, 64, 256)
    assert g.grid.length_x / g.grid.nx == s.grid.length_x / s.grid.nx  # the same dx
    spacing = [p.grid.length_x / round(np.sqrt(p.n_actuators)) for p in (s, g)]
    assert spacing == [2.75, 2.75]
    assert g.name != s.name  # its own warm-up transients in the cache
    # a jet's shape is the same function of the distance to it on both lattices (each less
    # its own domain's mean, which its minimum far from the jet is)
    small_jet, large_jet = (np.sort(p.actuators[0] - p.actuators[0].min())[-20:] for p in (s, g))
    np.testing.assert_allclose(large_jet, small_jet, atol=1e-6)
    small_layout, large_layout = (local_actor_layout(p, 5) for p in (s, g))
    for key in ("window_names", "parameter_names"):
        assert large_layout[key] == small_layout[key]
    assert len(large_layout["sensor_windows"]) == 256


def chaos(name: str, mu: float, renormalisations: int = 40):
    """The leading Lyapunov exponent at ``mu`` and the mean and std of ``c1`` along the
    trajectory (``leading_lyapunov_exponent``, from the env's warmed-up state)."""
    found = leading_lyapunov_exponent(pde_entry(name).make(), [[mu]], renormalisations)
    return found.exponent[0], found.c1_mean[0], found.c1_std[0]


def test_the_larger_lattice_is_the_same_extensive_chaos():
    # measured at mu = 0: exponents 0.169 and 0.184 per time unit; c1 11.97 +- 3.01 and
    # 14.65 +- 2.13 (the small square's density is lower, as 1-D KS's on L = 22 is)
    small, large = chaos("ks2d-8x8", 0.0), chaos("ks2d-16x16", 0.0)
    assert small[0] > 0.1 and large[0] > 0.1, (small, large)
    assert 1.0 < large[1] / small[1] < 1.4, (small, large)
    assert large[2] / large[1] < small[2] / small[1]  # more independent cells: smaller spread


@pytest.mark.slow
@pytest.mark.parametrize("mu", [0.121, -0.2])
def test_the_larger_lattice_is_chaotic_at_the_test_points(mu):
    exponent, energy, _ = chaos("ks2d-16x16", mu, renormalisations=30)
    assert exponent > 0.1 and 10 < energy < 20, (exponent, energy)


def test_the_larger_lattice_steps_as_a_vector_env_and_its_mean_stays_zero():
    env = make_vec(pde_entry("ks2d-16x16").env_id, 2, mu=0.2, max_episode_steps=20)
    obs, info = env.reset(seed=0)
    assert obs.shape == (2, 256 + 1) and obs.dtype == np.float32
    action = np.ones((2, 256), np.float32)
    for _ in range(20):
        obs, _, terminated, _, info = env.step(action)
    assert np.all(np.isfinite(info["state"])) and not terminated.any()
    np.testing.assert_allclose(info["state"].mean(axis=(1,)), 0.0, atol=1e-9)
