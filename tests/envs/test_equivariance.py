"""Layout symmetries, found from the layout data and the PDE's own solver: the groups they give
are the known ones (KS: the quarter shifts with ``mu -> -mu``; 2-D KS: the even lattice shifts
and the diagonal steps with ``mu -> -mu``; Kolmogorov flow: every lattice shift; forced Burgers:
none), and each image of an env transition is a transition of the env, exactly."""

import numpy as np
import pytest
import torch

from sparsepolicy.envs import LayoutSymmetry, build_control, layout_symmetries, pde_entry


def symmetries(name):
    pde = pde_entry(name).pde
    return pde, {(g.offset, tuple(g.parameter_signs)) for g in layout_symmetries(pde)}


def test_ks_has_the_quarter_shifts_with_mu_to_minus_mu_and_the_half_shift():
    pde, found = symmetries("ks")
    quarter = pde.grid.n_points // 4  # L / 4 = 5.5
    assert found == {
        ((0,), (1.0,)),
        ((quarter,), (-1.0,)),
        ((-quarter,), (-1.0,)),
        ((-2 * quarter,), (1.0,)),  # L / 2 (offsets lie in [-n/2, n/2))
    }


def test_ks2d_has_the_even_lattice_shifts_and_the_diagonal_steps_with_mu_to_minus_mu():
    pde, found = symmetries("ks2d")
    step = pde.grid.nx // 4
    expected = set()
    for i in range(-2, 2):
        for j in range(-2, 2):
            if (i + j) % 2 == 0:  # (1, 0) turns cos(4 pi x / L) over and leaves the y part
                expected.add(((i * step, j * step), (-1.0,) if i % 2 else (1.0,)))
    assert found == expected and len(found) == 8


def test_kolmogorov_flow_has_every_lattice_shift_and_its_8x8_lattice_the_forcing_periods():
    pde, found = symmetries("kolmogorov")
    assert len(found) == 16 and all(signs == (1.0,) for _, signs in found)
    pde, found = symmetries("kolmogorov-8x8")
    # a y step of pi / 4 is half a period of sin(4 y): -F, and Re cannot turn it over
    assert len(found) == 32 and all(offset[1] % 8 == 0 for offset, _ in found)


def test_forced_burgers_has_none_and_the_unforced_pdes_every_actuator_shift():
    assert symmetries("burgers")[1] == {((0,), (1.0, 1.0))}
    for name in ("allen-cahn", "kdv", "cdr"):
        pde, found = symmetries(name)
        assert len(found) == pde.n_actuators, name


def test_the_identity_comes_first():
    pde = pde_entry("ks").pde
    first = layout_symmetries(pde)[0]
    assert first.offset == (0,)
    for a, b in zip(
        (first.sensor_source, first.actuator_source, first.parameter_signs),
        (np.arange(pde.n_sensors), np.arange(pde.n_actuators), np.ones(1)),
        strict=True,
    ):
        np.testing.assert_array_equal(a, b)


def attractor_state(pde, mu):
    control = build_control(pde, 1, mu=mu, max_episode_steps=3)
    _, info = control.reset(np.arange(1), [np.random.default_rng(0)])
    return info["state"][0]


def transition(pde, mu, state, action):
    """``(obs, reward, next_obs)`` of one env step from ``state`` at ``mu``."""
    control = build_control(pde, 1, mu=mu, max_episode_steps=3)
    rng = [np.random.default_rng(0)]
    control.reset(np.arange(1), rng)
    control.y = torch.as_tensor(state[None])
    control.Y = pde.grid.forward(control.y)
    obs = np.concatenate([state[pde.sensor_indices], pde.parameters.observe(np.asarray(mu))])
    next_obs, reward, *_ = control.step(np.arange(1), action[None], rng)
    return obs.astype(np.float32)[None], reward, next_obs


def _shift(pde, field, offset):
    if pde.grid.ndim == 1:
        return np.roll(field, offset[0])
    return np.roll(field.reshape(pde.grid.shape), (offset[1], offset[0]), axis=(0, 1)).ravel()


@pytest.mark.parametrize(
    ("name", "mu"), [("ks", (0.17,)), ("ks2d", (0.121,)), ("kolmogorov", (95.0,))]
)
def test_each_image_of_a_transition_is_a_transition_of_the_env(name, mu):
    pde = pde_entry(name).pde
    state = attractor_state(pde, mu)
    action = np.random.default_rng(1).uniform(-1, 1, (1, pde.n_actuators))
    obs, reward, next_obs = transition(pde, mu, state, action[0])
    group = layout_symmetries(pde)
    assert len(group) > 1
    for g in group:
        moved_mu = tuple(np.asarray(mu) * g.parameter_signs)
        moved_state = _shift(pde, state, g.offset)
        image = transition(pde, moved_mu, moved_state, g.actions(action)[0])
        np.testing.assert_array_equal(image[0], g.observations(obs))
        assert image[1] == pytest.approx(reward, rel=1e-12)
        scale = np.abs(next_obs).max()
        np.testing.assert_allclose(image[2], g.observations(next_obs), atol=1e-6 * scale)


def test_a_shift_that_is_no_symmetry_moves_the_transition_off_the_env():
    """The check can fail: the image under the L / 8 shift (the forcing's cos turns into its
    sin) is no transition of KS at any mu of the box's sign maps."""
    pde = pde_entry("ks").pde
    state = attractor_state(pde, (0.17,))
    action = np.zeros((1, pde.n_actuators))
    _, _, next_obs = transition(pde, (0.17,), state, action[0])
    eighth = pde.grid.n_points // 8
    sources = (np.arange(pde.n_actuators) - 1) % pde.n_actuators
    g = LayoutSymmetry((eighth,), (pde.grid.dx * eighth,), sources, sources, np.ones(1))
    for sign in (1.0, -1.0):
        image = transition(pde, (0.17 * sign,), _shift(pde, state, g.offset), action[0])
        assert np.abs(image[2][:, :-1] - g.observations(next_obs)[:, :-1]).max() > 1e-3
