"""Hidden unstable modes against known answers: KS's linearisation at 0 is the Fourier
multiplier ``k^2 - k^4``, so its unstable modes, their growth rates and which of them a
lattice of point sensors and symmetric jets sees are known in closed form."""

import itertools

import numpy as np
import pytest

from sparsepolicy.envs import (
    FisherKPP,
    KuramotoSivashinsky,
    KuramotoSivashinsky2D,
    linear_modes,
    step_jacobian,
)


def ks_rates(length: float, dims: int) -> list[float]:
    """``k^2 - k^4`` of every unstable Fourier direction (cos and sin of each ``+-k`` pair)."""
    rates = []
    top = int(length / (2 * np.pi)) + 1
    for n in itertools.product(range(-top, top + 1), repeat=dims):
        k2 = (2 * np.pi / length) ** 2 * sum(v * v for v in n)
        if 0 < k2 < 1:
            rates.append(k2 - k2 * k2)  # one of the pair's two directions per wavevector
    return sorted(rates, reverse=True)


def test_the_step_jacobian_of_ks_is_its_fourier_multiplier():
    pde = KuramotoSivashinsky()
    jacobian = step_jacobian(pde, [0.1])
    # a Fourier multiplier is a circulant: symmetric here, every row a shift of the first
    np.testing.assert_allclose(jacobian, jacobian.T, atol=1e-9)
    np.testing.assert_allclose(jacobian[5], np.roll(jacobian[0], 5), atol=1e-9)


def test_ks_unstable_modes_grow_at_k2_minus_k4_and_the_paper_layout_sees_them_all():
    modes = linear_modes(KuramotoSivashinsky(), [0.225])
    # L = 22: n = 1, 2, 3 unstable (k = 0.29, 0.57, 0.86), each a cos and a sin direction
    np.testing.assert_allclose(modes.growth_rates, ks_rates(22.0, 1), rtol=1e-3)
    assert len(modes.growth_rates) == 6
    assert not modes.hidden.any() and modes.fastest_hidden == 0.0


def test_four_actuators_on_the_papers_domain_cannot_see_its_second_mode():
    # spacing L / 4: sin(4 pi x / L) in the phase of the lattice vanishes at every sensor and
    # is orthogonal to every (even) jet; it grows at k^2 - k^4, k = 4 pi / 22
    modes = linear_modes(KuramotoSivashinsky(n_actuators=4), [0.0])
    k2 = (4 * np.pi / 22) ** 2
    assert modes.unseen.sum() == modes.unreached.sum() == 1
    assert modes.fastest_hidden == pytest.approx(k2 - k2 * k2, rel=1e-3)


def test_a_4x4_lattice_on_ks2d_hides_13_of_its_36_unstable_directions_and_8x8_none():
    # The lattice samples the Fourier directions of each shell |n|^2 = 4, 5, 8, 10 onto fewer
    # lattice patterns (2 + 4 + 3 + 4 hidden: the Nyquist wavenumber 2 in the lattice's phase,
    # and 3 aliased onto -1 within its shell); 8 x 8 resolves every unstable wavenumber.
    modes = linear_modes(KuramotoSivashinsky2D(), [0.121])
    np.testing.assert_allclose(modes.growth_rates, ks_rates(22.0, 2), rtol=1e-3)
    assert len(modes.growth_rates) == 36
    assert modes.unseen.sum() == modes.unreached.sum() == 13
    shell_5 = 5 * (2 * np.pi / 22) ** 2
    assert modes.fastest_hidden == pytest.approx(shell_5 - shell_5**2, rel=1e-3)
    assert not linear_modes(KuramotoSivashinsky2D(per_side=8), [0.121]).hidden.any()


def test_bilinear_actuation_reaches_no_mode_at_the_zero_state():
    modes = linear_modes(FisherKPP(), [0.25, 0.6])
    assert modes.bilinear and len(modes.growth_rates) > 0
    assert modes.unreached.all()
    # a law's value at 0 changes the linearisation (u(0) y): the test does not decide
    assert not modes.hidden.any() and modes.fastest_hidden == 0.0
