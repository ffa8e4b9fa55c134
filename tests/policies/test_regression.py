"""Sparse recovery with the supervised front end: exact supports, refitted coefficients."""

import numpy as np
import pytest
import torch

from sparsepolicy.policies import PolynomialLibrary, SparsePolynomialRegressor

TRUE = {"1": 0.5, "x1": 1.5, "x2 x3": -2.0, "x4^3": 0.8, "x1^2 x4": -0.6}


@pytest.fixture(scope="module")
def data():
    """A sparse cubic in 4 inputs (5 of 35 terms), noise 0.01; x4 and x4^3 correlate at 0.92."""
    rng = np.random.default_rng(0)
    x = rng.uniform(-2, 2, size=(400, 4))
    library = PolynomialLibrary(4, 3)
    names = library.feature_names()
    coef = np.zeros(len(names))
    for name, value in TRUE.items():
        coef[names.index(name)] = value
    theta = library(torch.from_numpy(x)).numpy()
    y = theta @ coef + 0.01 * rng.normal(size=len(x))
    return x, y, theta, coef


@pytest.fixture(scope="module")
def l0_model(data):
    x, y, _, _ = data
    return SparsePolynomialRegressor(degree=3, sparsity="l0").fit(x, y)


def test_l0_recovers_support_and_coefficients(data, l0_model):
    _, _, _, coef = data
    fitted = l0_model.coef_[:, 0]
    assert l0_model.coef_.shape == (35, 1)
    np.testing.assert_array_equal(fitted != 0, coef != 0)
    support = coef != 0
    np.testing.assert_allclose(fitted[support], coef[support], rtol=0.02)


def test_least_squares_gives_no_exact_zeros(data):
    _, y, theta, coef = data
    lstsq = np.linalg.lstsq(theta, y, rcond=None)[0]
    assert np.count_nonzero(lstsq) == 35  # dense: sparsity has to come from the penalty


def test_l1_ends_with_the_exact_support_and_unshrunk_coefficients(data):
    x, y, _, coef = data
    model = SparsePolynomialRegressor(degree=3, sparsity="l1").fit(x, y)
    fitted = model.coef_[:, 0]
    support = coef != 0
    np.testing.assert_array_equal(fitted != 0, support)
    # the least-squares refit of the support removes L1's bias toward zero
    np.testing.assert_allclose(fitted[support], coef[support], rtol=0.02)
    dense = SparsePolynomialRegressor(degree=3, sparsity="l1", prune_tolerance=0.0).fit(x, y)
    assert np.count_nonzero(dense.coef_) > 5  # without the pruning L1 leaves small terms


def test_clean_two_output_problem_gives_exactly_the_true_support():
    """Three inputs in [-1, 1], degree 3, two outputs with intercepts, pure powers and
    products, 1% noise, 3000 samples: the support is exact and every coefficient within 2%."""
    rng = np.random.default_rng(3)
    x = rng.uniform(-1, 1, size=(3000, 3))
    library = PolynomialLibrary(3, 3)
    names = library.feature_names()
    true = np.zeros((len(names), 2))
    for (name, output), value in {
        ("1", 0): 0.4, ("x1", 0): 1.2, ("x2^2", 0): -0.8, ("x1 x3", 0): 0.6,
        ("1", 1): -0.3, ("x3^3", 1): 0.9, ("x1 x2", 1): -1.1, ("x2", 1): 0.5,
    }.items():  # fmt: skip
        true[names.index(name), output] = value
    clean = library(torch.from_numpy(x)).numpy() @ true
    y = clean + 0.01 * clean.std(axis=0) * rng.normal(size=clean.shape)
    for sparsity in ("l0", "l1"):
        model = SparsePolynomialRegressor(degree=3, sparsity=sparsity).fit(x, y)
        np.testing.assert_array_equal(model.coef_ != 0, true != 0, err_msg=sparsity)
        support = true != 0
        np.testing.assert_allclose(model.coef_[support], true[support], rtol=0.02)
        np.testing.assert_allclose(model.predict(x), model.equations().to_callable()(x), atol=1e-12)


def test_predict_and_equations(data, l0_model):
    x, y, theta, _ = data
    prediction = l0_model.predict(x)
    assert prediction.shape == y.shape
    np.testing.assert_allclose(prediction, theta @ l0_model.coef_[:, 0], rtol=1e-12)
    assert np.sqrt(np.mean((prediction - y) ** 2)) < 0.02
    eqs = l0_model.equations(precision=1)
    assert str(eqs) == "y1 = -2.0 x2 x3 + 1.5 x1 + 0.8 x4^3 - 0.6 x1^2 x4 + 0.5"
    np.testing.assert_allclose(eqs.to_callable()(x)[:, 0], prediction, rtol=1e-10)
    assert l0_model.feature_names_ == PolynomialLibrary(4, 3).feature_names()


def test_fit_is_deterministic_and_leaves_global_rng_alone():
    rng = np.random.default_rng(1)
    x, y = rng.normal(size=(60, 2)), rng.normal(size=(60, 2))
    state = torch.get_rng_state()
    first = SparsePolynomialRegressor(degree=2, max_iter=200).fit(x, y)
    assert torch.equal(torch.get_rng_state(), state)
    second = SparsePolynomialRegressor(degree=2, max_iter=200).fit(x, y)
    np.testing.assert_array_equal(first.coef_, second.coef_)
    other = SparsePolynomialRegressor(degree=2, max_iter=200, random_state=1).fit(x, y)
    assert not torch.equal(other.model_.gate.log_alpha, first.model_.gate.log_alpha)
    assert first.predict(x).shape == (60, 2)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"sparsity": "l2"}, "sparsity"),
        ({"degree": -1}, "degree"),
        ({"l0_penalty": -1.0}, "l0_penalty"),
        ({"lr": 0.0}, "lr"),
        ({"max_iter": 0}, "max_iter"),
        ({"prune_tolerance": -0.1}, "prune_tolerance"),
    ],
)
def test_argument_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SparsePolynomialRegressor(**kwargs)


def test_data_validation():
    model = SparsePolynomialRegressor(degree=1, max_iter=5)
    with pytest.raises(ValueError, match="not fitted"):
        model.predict(np.zeros((2, 2)))
    with pytest.raises(ValueError, match="same number of rows"):
        model.fit(np.zeros((3, 2)), np.zeros(4))
    with pytest.raises(ValueError, match="finite"):
        model.fit(np.array([[0.0, np.nan]]), np.zeros(1))
    with pytest.raises(ValueError, match="X must have 2"):
        model.fit(np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match="output_names"):
        SparsePolynomialRegressor(output_names=["a"], max_iter=5).fit(
            np.zeros((3, 2)), np.zeros((3, 2))
        )
