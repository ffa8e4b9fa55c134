"""Symmetries of the 2-D PDEs and of the shared law on their lattices.

2-D KS (forcing ``cos(4 pi x / L) + cos(4 pi y / L)``, 4 x 4 jets): the quarter turns and the
reflections about the origin, and a shift by two lattice steps (half the domain, a forcing
period), for every ``mu``; a diagonal shift by one step with ``mu -> -mu``; any lattice shift at
``mu = 0``. Kolmogorov flow (``sin(4 y)`` on ``2 pi``, 4 x 4): the lattice shifts along ``x``
and ``y`` (one step in ``y`` is a forcing period) and the half turn, for every ``Re``; not the
quarter turn. The environment commutes with each (to the FFT's round-off); the shared law
commutes exactly with the lattice shifts, and its compass names turn with the lattice.
"""

import numpy as np
import pytest
import sympy
import torch

from sparsepolicy.envs import (
    KolmogorovFlow,
    KuramotoSivashinsky2D,
    build_control,
    local_actor_layout,
)
from sparsepolicy.policies import make_actor

KS2D, KOLMOGOROV = KuramotoSivashinsky2D(), KolmogorovFlow()


def transform(pde, field: np.ndarray, kind: str, steps: int = 1) -> np.ndarray:
    """A flat field moved by a symmetry of the square grid: ``shift-x`` / ``shift-y`` /
    ``shift-xy`` by ``steps`` lattice spacings, ``quarter-turn`` ``(x, y) -> (-y, x)``,
    ``half-turn``, ``reflect-x`` ``x -> -x``."""
    n = pde.grid.nx
    f = field.reshape(pde.grid.shape)
    i = np.arange(n)
    spacing = n // round(np.sqrt(pde.n_actuators))
    if kind == "shift-x":
        out = np.roll(f, steps * spacing, axis=1)
    elif kind == "shift-y":
        out = np.roll(f, steps * spacing, axis=0)
    elif kind == "shift-xy":
        out = np.roll(f, (steps * spacing, steps * spacing), axis=(0, 1))
    elif kind == "quarter-turn":  # f'(x, y) = f(y, -x)
        out = f[(-i[None, :]) % n, i[:, None]]
    elif kind == "half-turn":
        out = f[(-i[:, None]) % n, (-i[None, :]) % n]
    elif kind == "reflect-x":
        out = f[:, (-i) % n]
    else:
        raise ValueError(kind)
    return out.ravel()


def actuator_permutation(pde, kind: str, steps: int = 1) -> np.ndarray:
    """``perm[m]``: the actuator that actuator ``m``'s shape becomes under the transformation."""
    moved = np.stack([transform(pde, s, kind, steps) for s in pde.actuators])
    perm = np.argmax(moved, axis=1)[:, None] == np.argmax(pde.actuators, axis=1)[None, :]
    assert np.all(perm.sum(axis=1) == 1)
    perm = np.argmax(perm, axis=1)
    np.testing.assert_allclose(pde.actuators[perm], moved, atol=1e-12)
    return perm


def one_step(pde, mu, state: np.ndarray, action: np.ndarray) -> np.ndarray:
    control = build_control(pde, 1, mu=mu, max_episode_steps=3)
    rng = [np.random.default_rng(0)]
    control.reset(np.arange(1), rng)
    control.y = torch.as_tensor(state[None])
    control.Y = pde.grid.forward(control.y)
    *_, info = control.step(np.arange(1), action[None], rng)
    return info["state"][0]


def attractor_state(pde, mu) -> np.ndarray:
    control = build_control(pde, 1, mu=mu, max_episode_steps=3)
    _, info = control.reset(np.arange(1), [np.random.default_rng(0)])
    return info["state"][0]


SYMMETRIES = [
    (KS2D, (0.121,), (0.121,), "quarter-turn", 1),
    (KS2D, (0.225,), (0.225,), "reflect-x", 1),
    (KS2D, (0.15,), (-0.15,), "shift-xy", 1),
    (KS2D, (0.2,), (0.2,), "shift-x", 2),
    (KS2D, (0.0,), (0.0,), "shift-y", 1),
    (KOLMOGOROV, (45.0,), (45.0,), "shift-x", 1),
    (KOLMOGOROV, (95.0,), (95.0,), "shift-y", 1),
    (KOLMOGOROV, (45.0,), (45.0,), "half-turn", 1),
]


@pytest.mark.parametrize(("pde", "mu", "moved_mu", "kind", "steps"), SYMMETRIES)
def test_the_2d_envs_commute_with_their_symmetries(pde, mu, moved_mu, kind, steps):
    state = attractor_state(pde, mu)
    action = np.random.default_rng(1).uniform(-1, 1, pde.n_actuators)
    perm = actuator_permutation(pde, kind, steps)
    moved_action = np.empty_like(action)
    moved_action[perm] = action
    after = one_step(pde, mu, state, action)
    moved_after = one_step(pde, moved_mu, transform(pde, state, kind, steps), moved_action)
    scale = np.abs(after).max()
    np.testing.assert_allclose(moved_after, transform(pde, after, kind, steps), atol=1e-9 * scale)


@pytest.mark.parametrize(
    ("pde", "mu", "kind"), [(KOLMOGOROV, (45.0,), "quarter-turn"), (KS2D, (0.2,), "shift-x")]
)
def test_what_is_no_symmetry_does_not_commute(pde, mu, kind):
    state = attractor_state(pde, mu)
    action = np.zeros(pde.n_actuators)
    after = one_step(pde, mu, state, action)
    moved_after = one_step(pde, mu, transform(pde, state, kind), action)
    assert np.abs(moved_after - transform(pde, after, kind)).max() > 1e-3


def local_law(pde, seed=0):
    torch.manual_seed(seed)
    actor = make_actor(
        "local_polynomial",
        obs_dim=pde.n_sensors + pde.parameters.dim,
        act_dim=pde.n_actuators,
        **local_actor_layout(pde, 5),
        sparsity="none",
        init_bound=0.3,
    )
    return actor.double().eval()


def observation(pde, sensors: np.ndarray, mu) -> torch.Tensor:
    return torch.as_tensor(np.concatenate([sensors, pde.parameters.observe(np.asarray(mu))]))[None]


@pytest.mark.parametrize(
    ("pde", "mu", "moved_mu", "kind", "steps"),
    [s for s in SYMMETRIES if s[3].startswith("shift")],
)
@torch.no_grad()
def test_the_shared_law_commutes_exactly_with_the_lattice_shifts(pde, mu, moved_mu, kind, steps):
    actor = local_law(pde)
    perm = actuator_permutation(pde, kind, steps)
    sensors = np.random.default_rng(2).normal(0, 1, pde.n_sensors)
    moved = np.empty_like(sensors)
    moved[perm] = sensors  # collocated: sensors move with their actuators
    a = actor(observation(pde, sensors, mu))[0]
    b = actor(observation(pde, moved, moved_mu))[0]
    torch.testing.assert_close(b[perm], a, rtol=0, atol=1e-12)


#: How the quarter turn (x, y) -> (-y, x) turns the compass: E -> N -> W -> S -> E.
QUARTER_TURN = {"mE": "mN", "mN": "mW", "mW": "mS", "mS": "mE", "m0": "m0"}


@torch.no_grad()
def test_the_laws_compass_names_turn_with_the_lattice():
    # the law with its window variables renamed by the turn, on the turned state, is the law
    # on the state: the names say where each sensor is (at mu = 0, where the turn is a
    # symmetry of the law's parameter features too)
    pde = KS2D
    actor = local_law(pde, seed=3)
    law = actor.equations()
    assert set(QUARTER_TURN) == set(law.window_names)
    symbols = {s.name: s for s in law.symbols}
    expression = law.sympy[0]
    renamed = expression.subs(
        {symbols[a]: symbols[b] for a, b in QUARTER_TURN.items()}, simultaneous=True
    )
    order = list(law.window_names) + list(law.parameter_names)
    original = sympy.lambdify([symbols[n] for n in order], expression)
    turned = sympy.lambdify([symbols[n] for n in order], renamed)
    perm = actuator_permutation(pde, "quarter-turn")
    sensors = np.random.default_rng(4).normal(0, 1, pde.n_sensors)
    moved = np.empty_like(sensors)
    moved[perm] = sensors
    mu = np.zeros(1)
    inputs = law.local_inputs(np.concatenate([sensors, mu]))  # (Na, W + K)
    moved_inputs = law.local_inputs(np.concatenate([moved, mu]))
    for m in range(pde.n_actuators):
        assert turned(*moved_inputs[perm[m]]) == pytest.approx(original(*inputs[m]), abs=1e-12)
    # and the law is no function of the compass alone: without the renaming it differs
    assert any(
        abs(original(*moved_inputs[perm[m]]) - original(*inputs[m])) > 1e-6
        for m in range(pde.n_actuators)
    )
