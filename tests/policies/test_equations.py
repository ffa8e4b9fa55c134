"""Equations as data: text, LaTeX, sympy and the numpy callable, all equal to the torch actor."""

import numpy as np
import pytest
import sympy
import torch

from sparsepolicy.policies import (
    FourierLibrary,
    PolynomialLibrary,
    SparsePolynomialActor,
    SparsePolynomialRegressor,
)
from sparsepolicy.policies.equations import Equations, Law, Term, term_text

KS_NAMES = [f"m{i}" for i in range(1, 9)] + ["mu"]
SMALL_NAMES = ["m1", "m2", "m3", "mu"]  # 35 features at degree 3: quick to lambdify


def random_actor(sparsity: str, names=KS_NAMES, seed: int = 0, dtype=torch.float64):
    """An actor with random coefficients and gates, about 30% of the gates exactly off.

    Coefficients of size 0.05 keep float32 round-off of the 220-term sums near 1e-7.
    """
    torch.manual_seed(seed)
    actor = SparsePolynomialActor(
        len(names), 8, PolynomialLibrary(len(names), 3, names), sparsity=sparsity, action_scale=0.7
    ).to(dtype)
    with torch.no_grad():
        actor.dictionary.xi.normal_(0, 0.05)
        if sparsity == "l0":
            actor.dictionary.gate.log_alpha.uniform_(-6, 6)
    return actor.eval()


def actor_with(coefficients: dict[str, float], names=("m1", "m3", "mu"), **kwargs):
    """A one-output dense actor whose coefficients are given by feature name."""
    library = PolynomialLibrary(len(names), 2, list(names))
    actor = SparsePolynomialActor(len(names), 1, library, sparsity="none", **kwargs)
    features = library.feature_names()
    with torch.no_grad():
        actor.dictionary.xi.zero_()
        for name, value in coefficients.items():
            actor.dictionary.xi[features.index(name), 0] = value
    return actor.eval()


@pytest.mark.parametrize("sparsity", ["l0", "l1", "none"])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_callable_equals_the_torch_actor(sparsity, dtype):
    actor = random_actor(sparsity, names=SMALL_NAMES, dtype=dtype)
    eqs = actor.equations()
    obs = np.random.default_rng(1).normal(0, 0.7, size=(256, 4))
    with torch.no_grad():
        expected = actor(torch.from_numpy(obs).to(dtype)).double().numpy()
    np.testing.assert_allclose(eqs.to_callable()(obs), expected, rtol=0, atol=1e-6)
    if sparsity == "l0":
        assert 0 < actor.active_terms().count < 35 * 8  # some gates are exactly off
        assert sum(len(law.terms) for law in eqs.laws) == actor.active_terms().count


def test_callable_equals_the_ks_size_actor():
    actor = random_actor("l0", dtype=torch.float32)
    obs = np.random.default_rng(1).normal(0, 0.7, size=(256, 9))
    with torch.no_grad():
        expected = actor(torch.from_numpy(obs).float()).double().numpy()
    np.testing.assert_allclose(actor.equations().to_callable()(obs), expected, atol=1e-6)


def test_sympy_expressions_are_the_laws():
    actor = random_actor("l0", names=SMALL_NAMES)
    eqs = actor.equations()
    obs = np.random.default_rng(2).normal(size=(3, 4))
    symbols = sympy.symbols(SMALL_NAMES)
    assert eqs.symbols == tuple(symbols)
    with torch.no_grad():
        expected = actor(torch.from_numpy(obs)).numpy()
    for j, expr in enumerate(eqs.sympy):
        assert expr.has(sympy.tanh)
        for i in range(len(obs)):
            value = float(expr.xreplace(dict(zip(symbols, map(sympy.Float, obs[i]), strict=True))))
            assert value == pytest.approx(expected[i, j], abs=1e-9)


def test_text_like_the_paper():
    actor = actor_with({"m3": -7.524, "m1^2": 0.226, "m1 mu": -2.128, "1": 0.0004})
    assert str(actor.equations()) == "a1 = tanh(-7.524 m3 - 2.128 m1 mu + 0.226 m1^2 + 0.0004)"
    scaled = actor_with({"mu^2": 0.5}, action_scale=0.25)
    assert str(scaled.equations(precision=2)) == "a1 = 0.25 tanh(0.50 mu^2)"
    assert str(actor_with({}).equations()) == "a1 = tanh(0)"


def test_latex():
    latex = actor_with({"m3": -7.524, "m1^2": 0.226, "m1 mu": -2.128}).equations().latex()
    assert latex == r"a_{1} = \tanh\left(-7.524 m_{3} - 2.128 m_{1} \mu + 0.226 m_{1}^{2}\right)"
    tiny = actor_with({"m1": 4.2e-5}).equations().latex()
    assert r"4.2 \cdot 10^{-5} m_{1}" in tiny


def test_terms_are_sorted_feature_names():
    actor = random_actor("l0", names=SMALL_NAMES)
    eqs = actor.equations()
    names = actor.library.feature_names()
    symbols = actor.library.symbols()
    for law in eqs.laws:
        magnitudes = [abs(t.coefficient) for t in law.terms]
        assert magnitudes == sorted(magnitudes, reverse=True)
        assert {term_text(t.feature, symbols) for t in law.terms} <= set(names)
    assert str(eqs).splitlines()[0].startswith("a1 = 0.7 tanh(")


def test_physical_parameter_substitution():
    # The KS observation carries 10 mu: the law in physical mu has the mu terms scaled.
    actor = actor_with({"m3": -7.524, "m1 mu": -2.128, "mu^2": 0.5})
    eqs = actor.equations(physical={"mu": 10.0})
    assert str(eqs) == (
        "a1 = tanh(50.000 mu^2 - 21.280 m1 mu - 7.524 m3)\n"
        "(in physical mu; the observation carries 10 mu)"
    )
    assert eqs.physical == {"mu": 10.0}
    observed = np.random.default_rng(3).normal(size=(32, 3))
    physical = observed.copy()
    physical[:, 2] /= 10.0
    with torch.no_grad():
        expected = actor(torch.from_numpy(observed).float()).double().numpy()
    np.testing.assert_allclose(eqs.to_callable()(physical), expected, atol=1e-6)


def test_physical_substitution_cdr():
    actor = random_actor("l0", names=["m1", "nu", "c", "r"])
    scales = {"nu": 100.0, "c": 10.0, "r": 10.0}  # observed nu/0.01, c/0.1, r/0.1
    eqs = actor.equations(physical=scales)
    assert str(eqs).endswith("(in physical nu, c, r; the observation carries 100 nu, 10 c, 10 r)")
    observed = np.random.default_rng(4).normal(size=(64, 4))
    physical = observed / np.array([1.0, 100.0, 10.0, 10.0])
    with torch.no_grad():
        expected = actor(torch.from_numpy(observed)).numpy()
    np.testing.assert_allclose(eqs.to_callable()(physical), expected, atol=1e-6)


def test_l1_law_keeps_the_small_terms_its_policy_uses():
    actor = actor_with({"m1": 0.5, "m3": 0.004, "mu": -0.03})
    actor.dictionary.sparsity = "l1"  # same coefficients read as an L1 policy
    assert str(actor.equations()) == "a1 = tanh(0.500 m1 - 0.030 mu + 0.004 m3)"


def test_fourier_and_polynomial_library():
    names = ["x", "mu"]
    library = PolynomialLibrary(2, 2, names) + FourierLibrary(2, 2, names)
    torch.manual_seed(5)
    actor = SparsePolynomialActor(2, 3, library, sparsity="l0", init_bound=None)
    actor = actor.double().eval()
    eqs = actor.equations(physical={"mu": 10.0})
    assert "sin(" in str(eqs)
    obs = np.random.default_rng(5).normal(size=(50, 2))
    physical = obs / np.array([1.0, 10.0])
    with torch.no_grad():
        expected = actor(torch.from_numpy(obs)).numpy()
    np.testing.assert_allclose(eqs.to_callable()(physical), expected, atol=1e-6)


def test_regressor_equations_have_no_tanh():
    x = np.random.default_rng(6).normal(size=(100, 2))
    model = SparsePolynomialRegressor(degree=1, sparsity="none", max_iter=300).fit(x, x[:, 0])
    text = str(model.equations(precision=1))
    assert text.startswith("y1 = 1.0 x1") and "tanh" not in text


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"physical": {"lambda_": 10.0}}, "physical keys"),
        ({"physical": {"mu": 0.0}}, "nonzero"),
        ({"precision": -1}, "precision"),
        ({"action_names": ["a"]}, "action_names"),
    ],
)
def test_argument_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        random_actor("l0", names=SMALL_NAMES).equations(**kwargs)


def test_callable_validates_shape():
    with pytest.raises(ValueError, match="4"):
        random_actor("none", names=SMALL_NAMES).equations().to_callable()(np.zeros((3, 8)))


def circle_law(fc_coefficient: float, fs_coefficient: float) -> Equations:
    """The issue's ``a_i = tanh(c m0 fc^2 + s m0 fs^2)``, on KS's ``fc^2 + fs^2 = mu^2``."""
    m0, fc, fs, mu = sympy.symbols("m0 fc fs mu")
    terms = (Term(fc_coefficient, m0 * fc**2), Term(fs_coefficient, m0 * fs**2))
    return Equations(
        [Law("a_i", terms)], (m0, fc, fs), squash=True, identities=[fc**2 + fs**2 - mu**2]
    )


def test_an_identity_collapses_two_terms_into_one():
    eqs = circle_law(-192.690, -192.690)
    assert str(eqs) == "a_i = tanh(-192.690 m0 mu^2)"
    assert eqs.latex() == r"a_{i} = \tanh\left(-192.690 m_{0} \mu^{2}\right)"
    assert eqs.text(simplified=False) == "a_i = tanh(-192.690 m0 fc^2 - 192.690 m0 fs^2)"
    assert eqs.latex(simplified=False).count("m_{0}") == 2
    # unequal coefficients: their common part on mu^2, and the difference kept (exactly)
    assert str(circle_law(-192.690, -192.664)) == "a_i = tanh(-192.664 m0 mu^2 - 0.026 m0 fc^2)"
    # nothing to collapse: the law as it is
    m0, fc = sympy.symbols("m0 fc")
    plain = Equations([Law("a_i", (Term(2.0, m0 * fc),))], (m0, fc), squash=False)
    assert plain.simplified is plain and str(plain) == "a_i = 2.000 m0 fc"


def test_the_collapsed_law_is_the_same_function_where_the_identities_hold():
    eqs = circle_law(-1.92690, -1.92664)
    rng = np.random.default_rng(6)
    m0, mu, phase = rng.normal(size=(3, 100))
    local = np.stack([m0, mu * np.cos(phase), mu * np.sin(phase)], axis=-1)
    assert eqs.simplified.symbols == sympy.symbols("m0 fc fs mu")
    assert len(eqs.simplified.laws[0].terms) == 2 and len(eqs.laws[0].terms) == 2
    collapsed = eqs.simplified.to_callable()(np.concatenate([local, mu[:, None]], axis=-1))
    np.testing.assert_allclose(collapsed, eqs.to_callable()(local), rtol=0, atol=1e-12)
