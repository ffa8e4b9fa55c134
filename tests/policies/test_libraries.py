"""Feature libraries: powers, names and the torch forward agree column by column."""

import json
import math

import numpy as np
import pytest
import sympy
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from sparsepolicy.policies import (
    ConcatLibrary,
    FourierLibrary,
    PolynomialLibrary,
    library_from_config,
)

KS_NAMES = [f"m{i}" for i in range(1, 9)] + ["mu"]


def evaluate_name(name: str, names: list[str], x: np.ndarray) -> np.ndarray:
    """Evaluate a pysindy-style monomial name (``1``, ``m1``, ``m1^2 mu``) independently."""
    out = np.ones(len(x))
    if name == "1":
        return out
    for token in name.split(" "):
        base, _, exponent = token.partition("^")
        out = out * x[:, names.index(base)] ** int(exponent or 1)
    return out


def evaluate_symbolic(library, x: np.ndarray) -> np.ndarray:
    fn = sympy.lambdify(library.symbols(), library.symbolic(), modules="numpy")
    return np.stack([np.broadcast_to(c, len(x)) for c in fn(*x.T)], axis=1)


@pytest.mark.parametrize(("n_inputs", "n_features"), [(9, 220), (11, 364)])
def test_paper_feature_counts(n_inputs, n_features):
    assert PolynomialLibrary(n_inputs, 3).n_features == n_features


@pytest.mark.parametrize("n_inputs", [1, 2, 5])
@pytest.mark.parametrize("degree", [0, 1, 2, 4])
def test_count_is_binomial(n_inputs, degree):
    library = PolynomialLibrary(n_inputs, degree)
    assert library.n_features == math.comb(n_inputs + degree, degree)
    if degree > 0:
        no_bias = PolynomialLibrary(n_inputs, degree, include_bias=False)
        assert no_bias.n_features == library.n_features - 1


def test_powers_matrix():
    library = PolynomialLibrary(4, 3)
    powers = library.powers.numpy()
    assert powers.dtype == np.int64 and powers.shape == (35, 4)
    assert len({tuple(r) for r in powers}) == 35  # every monomial once
    degrees = powers.sum(axis=1)
    assert degrees.max() == 3 and (np.diff(degrees) >= 0).all()  # graded, as in pysindy
    assert (powers[0] == 0).all()


def test_names_pysindy_style():
    library = PolynomialLibrary(3, 2, input_names=["m1", "m3", "mu"])
    assert library.feature_names() == [
        "1",
        "m1",
        "m3",
        "mu",
        "m1^2",
        "m1 m3",
        "m1 mu",
        "m3^2",
        "m3 mu",
        "mu^2",
    ]
    assert PolynomialLibrary(2, 1).feature_names() == ["1", "x1", "x2"]
    assert PolynomialLibrary(9, 3, KS_NAMES).feature_names()[-1] == "mu^3"


def test_names_keep_input_order_beyond_nine_inputs():
    names = [f"m{i}" for i in range(1, 11)] + ["nu"]
    assert "m2 m10" in PolynomialLibrary(11, 2, names).feature_names()


@pytest.mark.parametrize("names", [KS_NAMES, [f"m{i}" for i in range(1, 9)] + ["nu", "c", "r"]])
def test_each_name_matches_its_column(names):
    library = PolynomialLibrary(len(names), 3, names)
    x = np.random.default_rng(0).normal(size=(64, len(names)))
    columns = library(torch.from_numpy(x)).numpy()
    for i, name in enumerate(library.feature_names()):
        np.testing.assert_allclose(
            columns[:, i], evaluate_name(name, names, x), rtol=1e-12, err_msg=name
        )
    np.testing.assert_allclose(columns, evaluate_symbolic(library, x), rtol=1e-12)


@settings(max_examples=25, deadline=None)
@given(
    n_inputs=st.integers(1, 4),
    degree=st.integers(0, 3),
    include_bias=st.booleans(),
    seed=st.integers(0, 2**16),
)
def test_symbolic_matches_forward(n_inputs, degree, include_bias, seed):
    if degree == 0 and not include_bias:
        return
    library = PolynomialLibrary(n_inputs, degree, include_bias=include_bias)
    x = np.random.default_rng(seed).uniform(-2, 2, size=(16, n_inputs))
    np.testing.assert_allclose(
        library(torch.from_numpy(x)).numpy(), evaluate_symbolic(library, x), rtol=1e-12
    )


def test_gradcheck_float64():
    library = PolynomialLibrary(3, 3)
    x = torch.randn(5, 3, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(library, (x,))


def test_input_not_modified_and_dtype_kept():
    library = PolynomialLibrary(3, 3)
    for dtype in (torch.float32, torch.float64):
        x = torch.randn(7, 3, dtype=dtype)
        before, version = x.clone(), x._version
        out = library(x)
        assert out.dtype == dtype and out.shape == (7, 20)
        assert torch.equal(x, before) and x._version == version


def test_leading_batch_dims():
    library = PolynomialLibrary(3, 2)
    x = torch.randn(2, 4, 3)
    assert torch.equal(library(x), library(x.reshape(8, 3)).reshape(2, 4, 10))
    assert library(x[0, 0]).shape == (10,)


def test_moves_with_module_and_stays_integer():
    library = PolynomialLibrary(3, 2).double()
    assert library.powers.dtype == torch.int64
    assert library.state_dict() == {}  # derived from the config, not checkpointed


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n_inputs": 0}, "n_inputs"),
        ({"n_inputs": 2, "degree": -1}, "degree"),
        ({"n_inputs": 2, "degree": 1.5}, "degree"),
        ({"n_inputs": 2, "input_names": ["a"]}, "input_names"),
        ({"n_inputs": 2, "input_names": ["a", "a"]}, "unique"),
        ({"n_inputs": 2, "input_names": ["a", "b c"]}, "identifiers"),
        ({"n_inputs": 2, "input_names": "ab"}, "input_names"),
        ({"n_inputs": 2, "degree": 0, "include_bias": False}, "degree"),
        ({"n_inputs": 2, "parameter_inputs": [2], "parameter_degree": 1}, "parameter_inputs"),
        ({"n_inputs": 2, "parameter_inputs": [1, 1], "parameter_degree": 1}, "distinct"),
        ({"n_inputs": 2, "parameter_inputs": [1], "parameter_degree": -1}, "parameter_degree"),
        (
            {"n_inputs": 1, "parameter_inputs": [0], "parameter_degree": 0, "include_bias": False},
            "no features",
        ),
    ],
)
def test_argument_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        PolynomialLibrary(**kwargs)


@pytest.mark.parametrize("cap", [0, 1, 2])
def test_parameter_degree_keeps_exactly_the_monomials_under_the_cap(cap):
    # m1, m2 and two parameters p1, p2: the capped library is the full one's columns whose
    # joint degree in (p1, p2) is at most the cap, in the same order, with the same values
    names = ["m1", "m2", "p1", "p2"]
    full = PolynomialLibrary(4, 3, names)
    capped = PolynomialLibrary(4, 3, names, parameter_inputs=[2, 3], parameter_degree=cap)
    keep = full.powers[:, 2:].sum(1) <= cap
    assert torch.equal(capped.powers, full.powers[keep])
    # counted by hand: monomials of degree <= 3 - j in (m1, m2) times those of degree j in
    # (p1, p2), for j <= cap
    assert capped.n_features == sum(math.comb(2 + 3 - j, 2) * (j + 1) for j in range(cap + 1))
    x = torch.randn(7, 4, dtype=torch.float64)
    torch.testing.assert_close(capped(x), full(x)[:, keep], rtol=0, atol=0)
    names_kept = [n for n, k in zip(full.feature_names(), keep, strict=True) if k]
    assert capped.feature_names() == names_kept
    if cap == 1:
        assert "p1 m1^2" not in capped.feature_names()  # pysindy orders inputs: m1^2 p1
        assert "m1^2 p1" in capped.feature_names() and "m1 p1^2" not in capped.feature_names()


def test_forward_validates_input():
    library = PolynomialLibrary(3, 2)
    with pytest.raises(ValueError, match=r"n_inputs=3"):
        library(torch.randn(4, 2))
    with pytest.raises(ValueError, match="floating-point"):
        library(torch.ones(4, 3, dtype=torch.int64))


def test_fourier_library():
    library = FourierLibrary(2, n_frequencies=2, input_names=["x", "mu"])
    assert library.feature_names() == [
        "sin(x)",
        "cos(x)",
        "sin(mu)",
        "cos(mu)",
        "sin(2 x)",
        "cos(2 x)",
        "sin(2 mu)",
        "cos(2 mu)",
    ]
    x = np.random.default_rng(1).uniform(-4, 4, size=(32, 2))
    out = library(torch.from_numpy(x)).numpy()
    np.testing.assert_allclose(out[:, 5], np.cos(2 * x[:, 0]), rtol=1e-12)
    np.testing.assert_allclose(out, evaluate_symbolic(library, x), rtol=1e-12, atol=1e-15)
    assert torch.autograd.gradcheck(
        library, (torch.randn(3, 2, dtype=torch.float64, requires_grad=True),)
    )


def test_concatenation():
    names = ["a", "b"]
    poly, fourier = PolynomialLibrary(2, 2, names), FourierLibrary(2, 1, names)
    both = poly + fourier
    assert isinstance(both, ConcatLibrary)
    assert both.n_features == 6 + 4
    assert both.feature_names() == poly.feature_names() + fourier.feature_names()
    x = torch.randn(5, 2)
    assert torch.equal(both(x), torch.cat([poly(x), fourier(x)], dim=1))
    assert (both + poly).n_features == 16 and len((both + poly).parts) == 3  # flattened
    with pytest.raises(ValueError, match="input_names"):
        poly + FourierLibrary(2, 1)


@pytest.mark.parametrize(
    "library",
    [
        PolynomialLibrary(3, 2, ["m1", "m2", "mu"], include_bias=False),
        PolynomialLibrary(3, 3, ["m1", "m2", "mu"], parameter_inputs=[2], parameter_degree=1),
        FourierLibrary(3, 2),
        PolynomialLibrary(3, 1) + FourierLibrary(3, 1),
    ],
)
def test_config_round_trip(library):
    rebuilt = library_from_config(json.loads(json.dumps(library.config())))
    assert type(rebuilt) is type(library)
    assert rebuilt.feature_names() == library.feature_names()
    x = torch.randn(4, 3)
    assert torch.equal(rebuilt(x), library(x))


def test_unknown_library_type():
    with pytest.raises(ValueError, match="library type"):
        library_from_config({"type": "chebyshev", "n_inputs": 2})


def _feature_path_refused(library, monkeypatch):
    """Make ``library``'s features raise: a ``combine`` that still returns took the tensor."""

    def refuse(x):
        raise AssertionError("combine formed the features")

    monkeypatch.setattr(library, "forward", refuse)


@pytest.mark.parametrize(
    ("n_inputs", "degree", "include_bias", "parameter_degree"),
    [
        (9, 3, True, None),
        (9, 3, True, 1),
        (5, 3, False, None),
        (4, 2, True, None),
        (3, 1, True, None),
        (2, 0, True, None),
        (4, 4, True, None),
    ],
)
def test_combine_contracts_the_coefficient_tensor_exactly(
    n_inputs, degree, include_bias, parameter_degree, monkeypatch
):
    """A shared law's ``Theta(x) @ w`` from the coefficient tensor, without the features:
    equal to the features' value and gradients (in x and w) to float64 rounding."""
    caps = {"parameter_inputs": [n_inputs - 1], "parameter_degree": parameter_degree}
    library = PolynomialLibrary(n_inputs, degree, include_bias=include_bias, **caps)
    rows = 2**18 // library.n_features + 1  # large enough for the tensor (see combine)
    g = torch.Generator().manual_seed(n_inputs * 10 + degree)
    x = torch.randn(rows, n_inputs, dtype=torch.float64, generator=g).requires_grad_()
    w = torch.randn(library.n_features, 1, dtype=torch.float64, generator=g).requires_grad_()
    expected = library(x) @ w
    expected_grads = torch.autograd.grad(expected.square().sum(), (x, w))
    _feature_path_refused(library, monkeypatch)
    out = library.combine(x, w)
    grads = torch.autograd.grad(out.square().sum(), (x, w))
    torch.testing.assert_close(out, expected, rtol=1e-12, atol=1e-12)
    for got, want in zip(grads, expected_grads, strict=True):
        torch.testing.assert_close(got, want, rtol=1e-10, atol=1e-10)


def test_combine_in_float32_is_as_exact_as_the_features():
    """fp32, the training precision: on the 2-D KS window's library (5 sensors, 4 local
    parameters, 220 monomials), batch 256 x 64 actuators, both paths are within 1e-6 of the
    float64 law relative to its largest value; the gradients in w too."""
    library = PolynomialLibrary(9, 3)
    g = torch.Generator().manual_seed(0)
    x = torch.randn(256 * 64, 9, dtype=torch.float64, generator=g)
    w = 1e-2 * torch.randn(library.n_features, 1, dtype=torch.float64, generator=g)
    truth = library(x) @ w
    x32, w32 = x.float(), w.float().requires_grad_()
    out = library.combine(x32, w32)
    (grad,) = torch.autograd.grad(out.sum(), w32)
    scale = truth.abs().max()
    assert (out.double() - truth).abs().max() <= 1e-6 * scale
    grad_truth = library(x).sum(0, keepdim=True).T
    assert (grad.double() - grad_truth).abs().max() <= 1e-6 * grad_truth.abs().max()


@pytest.mark.parametrize(("n_inputs", "n_outputs", "rows"), [(9, 8, 4096), (5, 1, 64)])
def test_combine_keeps_the_features_where_they_are_cheaper(n_inputs, n_outputs, rows):
    """Many outputs sharing the features (a per-actuator law), or a small batch: the features,
    exactly today's product (no reordered sums)."""
    library = PolynomialLibrary(n_inputs, 3)
    x = torch.randn(rows, n_inputs)
    w = torch.randn(library.n_features, n_outputs)
    assert torch.equal(library.combine(x, w), library(x) @ w)


def test_combine_keeps_leading_dims_and_checks_its_input():
    library = PolynomialLibrary(9, 3)
    x = torch.randn(4, 1024, 9)
    w = torch.randn(library.n_features, 2)
    torch.testing.assert_close(library.combine(x, w), library(x) @ w, rtol=1e-5, atol=1e-4)
    with pytest.raises(ValueError, match="n_inputs=9"):
        library.combine(torch.randn(3, 8), w)
