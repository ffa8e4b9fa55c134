"""The shared local law: equivariant under the PDE's shifts by construction, one coefficient
vector and one set of gates for every actuator, its printed law is the policy (callable, sympy
per actuator, after save/load and pruning), and the layouts the PDEs declare."""

import re

import numpy as np
import pytest
import torch

from sparsepolicy.envs import (
    ConvectionDiffusionReaction,
    KuramotoSivashinsky,
    PeriodicGrid,
    local_actor_layout,
    pde_entry,
)
from sparsepolicy.policies import load_actor, make_actor, prune, save_actor, term_contributions


def local_actor(pde, window=3, init_bound=0.3, sparsity="l0", seed=0, parameter_degree=None):
    torch.manual_seed(seed)
    actor = make_actor(
        "local_polynomial",
        obs_dim=pde.n_sensors + pde.parameters.dim,
        act_dim=pde.n_actuators,
        **local_actor_layout(pde, window),
        sparsity=sparsity,
        init_bound=init_bound,
        parameter_degree=parameter_degree,
    )
    return actor.eval()


KS, CDR = KuramotoSivashinsky(), ConvectionDiffusionReaction()


def observations(pde, n=16, seed=1):
    rng = np.random.default_rng(seed)
    sensors = rng.normal(0.0, 1.0, (n, pde.n_sensors))
    mu = np.stack(
        [
            rng.uniform(lo, hi, n)
            for lo, hi in zip(pde.parameters.low, pde.parameters.high, strict=True)
        ],
        1,
    )
    return np.concatenate([sensors, pde.parameters.observe(mu)], axis=1)


@torch.no_grad()
def test_ks_law_commutes_with_the_ks_shifts():
    # KS is invariant under a shift by L/2 (4 actuators); a shift by L/4 (2 actuators) maps mu
    # to -mu (the forcing cos(4 pi x / L) changes sign): the shared law obeys both exactly
    actor = local_actor(KS).double()
    obs = torch.as_tensor(observations(KS))
    a = actor(obs)
    for shift, sign in ((4, 1.0), (2, -1.0)):
        moved = obs.clone()
        moved[:, :8] = torch.roll(obs[:, :8], shift, dims=1)
        moved[:, 8] = sign * obs[:, 8]
        torch.testing.assert_close(actor(moved), torch.roll(a, shift, dims=1), rtol=0, atol=1e-12)
    # a shift by one actuator is no symmetry of KS with this forcing: the law does not obey it
    moved = obs.clone()
    moved[:, :8] = torch.roll(obs[:, :8], 1, dims=1)
    assert not torch.allclose(actor(moved), torch.roll(a, 1, dims=1), atol=1e-3)


@torch.no_grad()
def test_cdr_law_commutes_with_a_shift_by_one_actuator():
    actor = local_actor(CDR, window=4).double()
    obs = torch.as_tensor(observations(CDR))
    moved = obs.clone()
    moved[:, :8] = torch.roll(obs[:, :8], 1, dims=1)
    torch.testing.assert_close(actor(moved), torch.roll(actor(obs), 1, dims=1), rtol=0, atol=1e-12)


def test_one_coefficient_vector_and_one_set_of_gates_for_every_actuator():
    actor = local_actor(KS)
    n_features = actor.library.n_features  # degree 3 in mL1, m0, mR1, fc, fs: C(8, 3) = 56
    assert n_features == 56
    assert tuple(actor.dictionary.xi.shape) == (56, 1)
    assert tuple(actor.dictionary.gate.log_alpha.shape) == (56, 1)
    assert actor.active_terms().count == 56
    # the penalty is that of one law, not of eight
    assert actor.regularization_loss().item() == pytest.approx(
        5e-4 * actor.dictionary.gate.expected_l0().item()
    )


@pytest.mark.parametrize("sparsity", ["l0", "l1", "none"])
def test_the_printed_law_is_the_policy(tmp_path, sparsity):
    actor = local_actor(KS, sparsity=sparsity)
    obs = observations(KS).astype(np.float32)
    with torch.no_grad():
        expected = actor(torch.as_tensor(obs)).numpy()
    physical = KS.parameters.physical_scales
    eqs = actor.equations(physical=physical)
    physical_obs = obs.astype(np.float64)
    physical_obs[:, 8] /= physical["mu"]  # the callable takes physical mu
    np.testing.assert_allclose(eqs.to_callable()(physical_obs), expected, atol=1e-6)
    # each actuator's written-out law, evaluated by sympy, is the same function
    row = {f"m{i + 1}": physical_obs[0, i] for i in range(8)} | {"mu": physical_obs[0, 8]}
    for i, expr in enumerate(eqs.per_actuator()):
        value = float(expr.subs({s: row[s.name] for s in expr.free_symbols}))
        assert value == pytest.approx(expected[0, i], abs=1e-6)
    # and after a save/load round trip (safetensors + config)
    save_actor(actor, tmp_path / "actor.safetensors")
    loaded = load_actor(tmp_path / "actor.safetensors").eval()
    with torch.no_grad():
        np.testing.assert_array_equal(loaded(torch.as_tensor(obs)).numpy(), expected)
    np.testing.assert_allclose(
        loaded.equations(physical=physical).to_callable()(physical_obs), expected, atol=1e-6
    )


@torch.no_grad()
def test_a_parameter_degree_of_one_keeps_the_law_affine_in_mu(tmp_path):
    # 56 terms, less fc^2, fc fs, fs^2 (times 1, mL1, m0, mR1) and the four cubics in (fc, fs)
    actor = local_actor(KS, parameter_degree=1).double()
    assert actor.library.n_features == 56 - 4 * 3 - 4 == 40
    obs = torch.as_tensor(observations(KS))
    pre = []
    for mu in (-0.3, 0.1, 0.5):  # equally spaced, in the observation's units
        moved = obs.clone()
        moved[:, 8] = mu
        pre.append(actor.preactivation(moved))
    # affine in mu: the second difference vanishes; the full library's does not
    torch.testing.assert_close(
        pre[0] - 2 * pre[1] + pre[2], torch.zeros_like(pre[0]), atol=1e-12, rtol=0
    )
    full = local_actor(KS).double()
    curved = [
        full.preactivation(torch.cat([obs[:, :8], torch.full((16, 1), m)], 1))
        for m in (-0.3, 0.1, 0.5)
    ]
    assert (curved[0] - 2 * curved[1] + curved[2]).abs().max() > 1e-3
    # still equivariant, and the same actor after a save/load round trip
    moved = obs.clone()
    moved[:, :8], moved[:, 8] = torch.roll(obs[:, :8], 2, dims=1), -obs[:, 8]
    torch.testing.assert_close(actor(moved), torch.roll(actor(obs), 2, dims=1), rtol=0, atol=1e-12)
    save_actor(actor.float(), tmp_path / "actor.safetensors")
    loaded = load_actor(tmp_path / "actor.safetensors").eval()
    assert loaded.parameter_degree == 1 and loaded.library.n_features == 40
    assert loaded.parameter_identities == actor.parameter_identities != ()
    x = obs.float()
    torch.testing.assert_close(loaded(x), actor(x), rtol=0, atol=0)


def test_the_law_prints_once_with_its_rule():
    text = str(local_actor(KS).equations(physical=KS.parameters.physical_scales))
    lines = text.splitlines()
    assert lines[0].startswith("a_i = tanh(") and "one law for every actuator i = 1..8" in lines[0]
    assert "  a1: mL1 = m8, m0 = m1, mR1 = m2" in lines
    assert "  a8: mL1 = m7, m0 = m8, mR1 = m1" in lines
    assert "fc = mu cos(4 pi x_i / 22), fs = mu sin(4 pi x_i / 22)" in text
    assert lines[-1] == "(in physical mu; the observation carries 10 mu)"
    latex = local_actor(KS).equations(physical=KS.parameters.physical_scales).latex()
    law, rule = latex.split(" \\\\\n")
    assert law.startswith(r"a_{i} = \tanh\left(")
    assert rule.startswith(r"i = 1, \dots, 8, m_{L1} = m_{i-1}, m_{0} = m_{i}, m_{R1} = m_{i+1}")
    cdr = local_actor(CDR, window=4).equations().latex().split(" \\\\\n")[1]
    assert "m_{L2} = m_{i-1}, m_{L1} = m_{i}, m_{R1} = m_{i+1}, m_{R2} = m_{i+2}" in cdr


def test_latex_subscripts_every_sensor_name():
    # m0 was m_{0} but mL1 mL_{1} and mN mN: every window name is m with its index below
    for pde, window in ((KS, 5), (pde_entry("ks2d").pde, 5)):
        latex = local_actor(pde, window=window).equations().latex()
        names = local_actor_layout(pde, window)["window_names"]
        assert all(f"m_{{{name[1:]}}}" in latex for name in names)
        assert re.search(r"m[A-Z]", latex) is None


#: One window variable in the 2-D rule: ``m_{E} = m_{p+1, q}``.
LATTICE_PIECE = re.compile(r"m_\{(\w+)\} = m_\{p([+-]\d+)?, q([+-]\d+)?\}")


@pytest.mark.parametrize("name", ["ks2d", "ks2d-8x8"])
def test_the_2d_latex_rule_gives_every_actuators_window(name):
    pde = pde_entry(name).pde
    rule = local_actor(pde, window=5).equations().latex().split(" \\\\\n")[1]
    n = round(np.sqrt(pde.n_actuators))
    assert rule.startswith(rf"i = p + {n} (q - 1), p, q = 1, \dots, {n}")
    offsets = {
        f"m{variable}": (int(dp or 0), int(dq or 0))
        for variable, dp, dq in LATTICE_PIECE.findall(rule)
    }
    layout = local_actor_layout(pde, 5)
    assert sorted(offsets) == sorted(layout["window_names"])
    for i, window in enumerate(layout["sensor_windows"]):
        p, q = i % n, i // n
        for variable, sensor in zip(layout["window_names"], window, strict=True):
            dp, dq = offsets[variable]
            assert (p + dp) % n + n * ((q + dq) % n) == sensor


def test_a_window_that_is_no_lattice_shift_is_written_per_actuator():
    layout = local_actor_layout(KS, 3)
    layout["sensor_windows"][0] = [1, 0, 7]  # actuator 1 reads its neighbours swapped
    actor = make_actor("local_polynomial", obs_dim=9, act_dim=8, **layout, sparsity="none")
    rule = actor.equations().latex().split(" \\\\\n")[1]
    assert r"a_{1}: m_{L1} = m_{2}, m_{0} = m_{1}, m_{R1} = m_{8}" in rule
    assert r"a_{8}: m_{L1} = m_{7}, m_{0} = m_{8}, m_{R1} = m_{1}" in rule


def ks_law(coefficients: dict[str, float]):
    """The shared KS law (window 3) with these coefficients by feature name, in the observed
    variables, every other term off."""
    actor = local_actor(KS, sparsity="none").double()
    names = actor.library.feature_names()
    with torch.no_grad():
        actor.dictionary.xi.zero_()
        for name, value in coefficients.items():
            actor.dictionary.xi[names.index(name), 0] = value
    return actor


def test_the_ks_law_prints_collapsed_through_fc2_plus_fs2_equal_mu2():
    # the observation carries 10 mu, and fc = 10 mu cos(...): -1.9269 observed is -192.690
    issue = ks_law({"m0 fc^2": -1.92690, "m0 fs^2": -1.92664})
    eqs = issue.equations(physical=KS.parameters.physical_scales)
    assert str(eqs).startswith("a_i = tanh(-192.664 m0 mu^2 - 0.026 m0 fc^2)   (one law")
    assert eqs.text(simplified=False).startswith("a_i = tanh(-192.690 m0 fc^2 - 192.664 m0 fs^2)")
    assert eqs.latex().startswith(r"a_{i} = \tanh\left(-192.664 m_{0} \mu^{2} - 0.026 m_{0} f")
    assert len(eqs.laws[0].terms) == 2  # the law itself is the actor's
    equal = ks_law({"m0 fc^2": -1.9269, "m0 fs^2": -1.9269, "mL1": 0.5})
    physical = equal.equations(physical=KS.parameters.physical_scales)
    assert str(physical).startswith("a_i = tanh(-192.690 m0 mu^2 + 0.500 mL1)   (one law")
    assert str(equal.equations()).startswith("a_i = tanh(-1.927 m0 mu^2 + 0.500 mL1)   (one law")


@pytest.mark.parametrize("name", ["ks", "ks2d"])
def test_the_collapsed_law_is_the_policy(name):
    # a random law with every term on, each X fs^2 given its X fc^2's coefficient: the pairs
    # collapse to X mu^2, and the printed law is still the actor on any observation (where
    # fc = mu cos, fs = mu sin hold, as the observation's mu makes them)
    pde = pde_entry(name).pde
    actor = local_actor(pde, window=5 if pde.grid.ndim == 2 else 3).double()
    names = actor.library.feature_names()
    with torch.no_grad():
        xi = actor.dictionary.xi
        for f, feature in enumerate(names):
            partner = feature.replace("fs^2", "fc^2").replace("fsy^2", "fsx^2")
            if partner != feature and partner in names:
                xi[f] = xi[names.index(partner)]
    eqs = actor.equations(physical=pde.parameters.physical_scales)
    assert len(eqs.simplified.laws[0].terms) < len(eqs.laws[0].terms)
    obs = observations(pde, n=64)
    with torch.no_grad():
        expected = actor(torch.as_tensor(obs)).numpy()
    physical = obs.copy()
    physical[:, pde.n_sensors :] *= np.asarray(pde.parameters.obs_scale)
    for simplified in (False, True):
        actions = eqs.to_callable(simplified=simplified)(physical)
        np.testing.assert_allclose(actions, expected, rtol=0, atol=1e-6)


@pytest.mark.parametrize("selection", ["contribution", "greedy"])
def test_pruning_ranks_the_shared_law_on_every_actuators_rows(selection):
    actor = local_actor(KS)
    obs = torch.as_tensor(observations(KS, n=64), dtype=torch.float32)
    contributions = term_contributions(actor, obs)
    # the contribution of a term is its RMS over all (state, actuator) rows
    rows = actor.dictionary_inputs(obs.to(actor.dictionary.xi.dtype))
    assert rows.shape == (64 * 8, 5)
    theta = actor.library(rows).double()
    expected = actor.dictionary.coefficients().double().abs()[:, 0] * theta.square().mean(0).sqrt()
    torch.testing.assert_close(contributions[:, 0], expected)
    prune(actor, obs, 5, selection=selection)
    assert actor.active_terms().count == 5  # five terms in total: one law
    phys = obs.double().numpy()
    phys[:, 8] /= 10.0
    with torch.no_grad():
        expected_actions = actor(obs).numpy()
    law = actor.equations(physical={"mu": 10.0})
    np.testing.assert_allclose(law.to_callable()(phys), expected_actions, atol=1e-6)
    assert len(law.laws[0].terms) == 5


def test_layouts_the_pdes_declare():
    ks = KS.local_layout(3)
    assert ks.window_names == ("mL1", "m0", "mR1") and ks.offsets.tolist() == [-8, 0, 8]
    assert ks.sensor_windows[0].tolist() == [7, 0, 1] and ks.sensor_windows[7].tolist() == [6, 7, 0]
    assert ks.parameters.names == ("fc", "fs")
    x = KS.grid.x[KS.sensor_indices]
    np.testing.assert_allclose(ks.parameters.weights[:, 0, 0], np.cos(4 * np.pi * x / 22))
    wide = KS.local_layout(5)
    assert wide.window_names == ("mL2", "mL1", "m0", "mR1", "mR2")
    cdr = CDR.local_layout(4)  # sensors half a spacing off the actuators: none is its own
    assert cdr.window_names == ("mL2", "mL1", "mR1", "mR2")
    assert cdr.offsets.tolist() == [-37, -12, 13, 38]
    assert cdr.parameters.names == ("nu", "c", "r")
    np.testing.assert_array_equal(cdr.parameters.weights[3], np.eye(3))
    big = KuramotoSivashinsky(length=44.0, n_points=128, n_actuators=16).local_layout(3)
    assert big.sensor_windows.shape == (16, 3) and big.offsets.tolist() == [-8, 0, 8]


class Irregular(KuramotoSivashinsky):
    """One sensor moved off its actuator: no longer shift-equivariant."""

    def __init__(self):
        super().__init__()
        self.sensor_indices = self.sensor_indices.copy()
        self.sensor_indices[3] += 1


class Uneven(KuramotoSivashinsky):
    """One actuator twice as wide."""

    def __init__(self):
        super().__init__()
        from sparsepolicy.envs import gaussian_actuators

        self.actuators = self.actuators.copy()
        self.actuators[2] = gaussian_actuators(PeriodicGrid(64, 22.0), [20], 1.6)[0]


def test_a_placement_that_is_not_shift_equivariant_is_refused_with_the_reason():
    with pytest.raises(ValueError, match="sensors sit at different offsets"):
        Irregular().local_layout(3)
    with pytest.raises(ValueError, match="actuator 3 is not actuator 1 shifted"):
        Uneven().local_layout(3)
    with pytest.raises(ValueError, match=r"window must be an integer in \[1, n_sensors=8\]"):
        KS.local_layout(9)


def test_the_64_jet_law_in_training_is_its_features_times_its_gated_coefficients():
    """On ``ks2d-8x8`` a batch of 256 has 16,384 windows: the law is contracted as a tensor
    (``PolynomialLibrary.combine``), not formed monomial by monomial. On one gate sample, in
    fp32, the law is within 1e-6 (relative to its largest value) of the features' product in
    float64, and its gradient in the gated coefficients within 1e-5, as the fp32 features'."""
    pde = pde_entry("ks2d-8x8").pde
    actor = local_actor(pde, window=5).train()
    obs = torch.from_numpy(observations(pde, n=256)).float()
    torch.manual_seed(3)
    actions = actor(obs)
    torch.manual_seed(3)
    weight = actor.dictionary.weight().detach()
    rows = actor.dictionary_inputs(obs)

    def law_and_grad(rows, weight, combine):
        weight = weight.clone().requires_grad_()
        law = actor.library.combine(rows, weight) if combine else actor.library(rows) @ weight
        (grad,) = torch.autograd.grad(torch.tanh(law).square().sum(), weight)
        return law.detach().double(), grad.double()

    truth = law_and_grad(rows.double(), weight.double(), combine=False)
    law = law_and_grad(rows, weight, combine=True)[0]
    assert torch.equal(actions, actor.action_scale * torch.tanh(law.float()).reshape(256, -1))
    for combine in (True, False):
        # The gradient sums 16,384 windows of either sign: fp32 keeps about 1e-5 of it.
        pairs = zip(law_and_grad(rows, weight, combine), truth, (1e-6, 1e-5), strict=True)
        for got, want, rtol in pairs:
            assert (got - want).abs().max() <= rtol * want.abs().max(), (combine, rtol)
