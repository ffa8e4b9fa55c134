"""Post-hoc distillation: a known sparse tanh-polynomial teacher is recovered by both methods."""

import copy
import dataclasses
import json

import numpy as np
import pytest
import torch

from sparsepolicy.policies import (
    DistillationReport,
    FourierLibrary,
    PolynomialLibrary,
    SparsePolynomialActor,
    distill_policy,
    load_actor,
    save_actor,
)
from sparsepolicy.policies.distill import require_method

# Two actuators, 4 terms each, of the 35 cubic monomials in 4 inputs. Small enough that on the
# seeded N(0, 1) data no |Theta Xi| reaches atanh(0.995) ~ 3, so the clip biases nothing.
TRUE = (
    {"1": 0.2, "x1": 0.5, "x2 x3": -0.4, "x4^3": 0.04},
    {"x2": -0.5, "x1 x4": 0.3, "x3^2": 0.15, "x1^2 x2": -0.08},
)
N = 800
METHODS = ("stlsq", "l0")


def true_coefficients(library):
    names = library.feature_names()
    coef = np.zeros((library.n_features, len(TRUE)))
    for j, law in enumerate(TRUE):
        for name, value in law.items():
            coef[names.index(name), j] = value
    return coef


def xi(actor):
    return actor.dictionary.xi.detach().double().numpy()


@pytest.fixture(scope="module")
def data():
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(N, 4))
    library = PolynomialLibrary(4, 3)
    coef = true_coefficients(library)
    actions = np.tanh(library(torch.from_numpy(obs)).numpy() @ coef)
    assert np.abs(actions).max() < 0.995  # the premise of exact recovery: nothing clipped
    noisy = np.clip(actions + 0.01 * rng.normal(size=actions.shape), -1, 1)
    return obs, actions, noisy, library, coef


@pytest.fixture(scope="module", params=METHODS)
def fitted(request, data):
    obs, actions, _, library, _ = data
    return request.param, *distill_policy(obs, actions, library, request.param)


def test_recovers_support_and_coefficients(data, fitted):
    _, _, _, _, coef = data
    method, actor, report = fitted
    fitted_coef = xi(actor)
    np.testing.assert_array_equal(fitted_coef != 0, coef != 0)
    np.testing.assert_allclose(fitted_coef[coef != 0], coef[coef != 0], rtol=0.02)
    assert report.method == method
    assert (report.n_samples, report.n_train, report.n_holdout) == (N, 640, 160)
    assert report.active_terms == 8 and report.clipped_fraction == 0
    assert report.feature_rank == report.n_features == 35
    assert min(report.holdout_r2) > 0.99 and min(report.train_r2) > 0.99
    assert report.holdout_action_rmse < 0.01 and max(report.holdout_rmse) < 0.01


def test_actor_is_tanh_of_theta_xi_and_matches_its_equations(fitted):
    _, actor, _ = fitted
    assert isinstance(actor, SparsePolynomialActor) and not actor.training
    assert actor.dictionary.sparsity == "none" and actor.action_scale == 1.0
    obs = torch.randn(256, 4, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        expected = torch.tanh(actor.library(obs) @ actor.dictionary.xi)
        torch.testing.assert_close(actor(obs), expected, rtol=0, atol=0)
        exact = copy.deepcopy(actor).double()(obs.double()).numpy()
    law = actor.equations().to_callable()
    np.testing.assert_allclose(law(obs.double().numpy()), exact, rtol=0, atol=1e-6)
    text = str(actor.equations())
    assert text.startswith("a1 = tanh(") and "x2 x3" in text and "x1^2 x2" in text


def test_save_load_round_trip(fitted, tmp_path):
    _, actor, _ = fitted
    loaded = load_actor(save_actor(actor, tmp_path / "distilled.safetensors"))
    obs = torch.randn(64, 4, generator=torch.Generator().manual_seed(2))
    with torch.no_grad():
        torch.testing.assert_close(loaded(obs), actor(obs), rtol=0, atol=0)


def test_report_is_frozen_and_json_serialisable(fitted):
    _, _, report = fitted
    assert isinstance(report, DistillationReport)
    with pytest.raises(dataclasses.FrozenInstanceError):
        report.method = "other"
    restored = json.loads(json.dumps(report.to_dict(), allow_nan=False))
    assert restored["holdout_r2"] == list(report.holdout_r2)
    assert restored.keys() == {f.name for f in dataclasses.fields(DistillationReport)}


def test_noisy_teacher_still_gives_the_support(data):
    # STLSQ only: an L0 fit costs ~3 s, and the L0 regressor's noise robustness is covered by
    # test_regression.py.
    obs, _, noisy, library, coef = data
    actor, report = distill_policy(obs, noisy, library)
    fitted_coef = xi(actor)
    np.testing.assert_array_equal(fitted_coef != 0, coef != 0)
    # Noise on the action is amplified by atanh near saturation: coefficients only roughly.
    np.testing.assert_allclose(fitted_coef[coef != 0], coef[coef != 0], rtol=0.15)
    assert min(report.holdout_r2) > 0.99


def test_saturated_teacher_is_clipped_to_finite_coefficients(data):
    obs, _, _, library, coef = data
    # A bang-bang-like teacher: exactly +-1 wherever the law exceeds 1/3.
    theta = library(torch.from_numpy(obs)).numpy()
    actions = np.clip(3 * theta @ coef, -1, 1)
    assert (np.abs(actions) == 1).mean() > 0.2
    actor, report = distill_policy(obs, actions, library)
    assert np.isfinite(xi(actor)).all() and report.active_terms > 0
    assert report.clipped_fraction > 0.2
    with torch.no_grad():
        predicted = actor(torch.from_numpy(obs).float()).double().numpy()
    assert np.isfinite(predicted).all()
    saturated = np.abs(actions) == 1
    assert (np.sign(predicted[saturated]) == actions[saturated]).mean() > 0.95
    with pytest.raises(ValueError, match="action_clip"):
        distill_policy(obs, actions, library, action_clip=1.0)  # atanh(1) is infinite


def test_deterministic_for_a_seed_and_leaves_torch_rng_alone(data):
    obs, _, noisy, library, _ = data
    state = torch.get_rng_state()
    first = distill_policy(obs, noisy, library, seed=3)
    assert torch.equal(torch.get_rng_state(), state)
    again = distill_policy(obs, noisy, library, seed=3)
    other = distill_policy(obs, noisy, library, seed=4)
    np.testing.assert_array_equal(xi(first[0]), xi(again[0]))
    assert first[1] == again[1]
    assert first[1].holdout_r2 != other[1].holdout_r2  # another split


def test_threshold_ignores_sample_count_and_units(data):
    obs, _, noisy, library, _ = data
    base, _ = distill_policy(obs, noisy, library, holdout=0)
    # Four copies of every pair: pysindy's own normalize_columns (L2 norms, ~sqrt(N)) would keep
    # more terms; the RMS normalisation gives the same fit.
    repeated, _ = distill_policy(np.tile(obs, (4, 1)), np.tile(noisy, (4, 1)), library, holdout=0)
    np.testing.assert_allclose(xi(repeated), xi(base), rtol=1e-4, atol=0)
    from pysindy.optimizers import STLSQ

    theta = library(torch.from_numpy(obs)).numpy()
    target = np.arctanh(np.clip(noisy, -0.995, 0.995))
    own = [
        np.count_nonzero(STLSQ(threshold=1.0, normalize_columns=True).fit(t, y).coef_)
        for t, y in [(theta, target), (np.tile(theta, (4, 1)), np.tile(target, (4, 1)))]
    ]
    assert own[1] > own[0]  # pysindy 2.1: the same threshold keeps more terms on more data
    # x1 observed in other units (x1 * 10): same support, coefficients rescaled by 10^-power.
    scaled_obs = obs * np.array([10.0, 1, 1, 1])
    scaled, _ = distill_policy(scaled_obs, noisy, library, holdout=0)
    factor = 10.0 ** -library.powers[:, 0].numpy()[:, None]
    np.testing.assert_array_equal(xi(scaled) != 0, xi(base) != 0)
    np.testing.assert_allclose(xi(scaled), xi(base) * factor, rtol=1e-4, atol=0)


def test_holdout_zero_and_torch_inputs(data):
    obs, actions, _, library, _ = data
    actor, report = distill_policy(
        torch.from_numpy(obs), torch.from_numpy(actions), library, holdout=0
    )
    assert (report.n_train, report.n_holdout) == (N, 0)
    assert report.holdout_r2 is None and report.holdout_rmse is None
    assert report.holdout_action_rmse is None and min(report.train_r2) > 0.99


def test_stlsq_takes_any_library_l0_only_polynomial(data):
    obs, actions, _, library, _ = data
    mixed = library + FourierLibrary(4)
    actor, report = distill_policy(obs, actions, mixed)
    assert actor.library.n_features == 35 + 8 and min(report.holdout_r2) > 0.99
    with pytest.raises(ValueError, match="library must be a PolynomialLibrary"):
        distill_policy(obs, actions, mixed, "l0")
    # a degree-capped library has no SparsePolynomialRegressor twin either
    capped = PolynomialLibrary(4, 3, parameter_inputs=[3], parameter_degree=1)
    with pytest.raises(ValueError, match="full polynomial features"):
        distill_policy(obs, actions, capped, "l0")


def test_constant_input_warns_that_the_law_is_not_identifiable(data):
    obs, actions, _, library, _ = data
    constant = obs.copy()
    constant[:, 3] = 0.5  # e.g. mu, when every rollout ran at one parameter value
    with pytest.warns(UserWarning, match="not identifiable"):
        _, report = distill_policy(constant, actions, library)
    assert report.feature_rank == 20 < report.n_features == 35  # the cubics in x1..x3


def test_missing_pysindy_names_the_extra(data, monkeypatch):
    obs, actions, _, library, _ = data
    monkeypatch.setitem(__import__("sys").modules, "pysindy.optimizers", None)
    with pytest.raises(ImportError, match=r"pip install sparsepolicy\[distill\]"):
        distill_policy(obs, actions, library)


def test_a_broken_pysindy_is_refused_before_any_work(monkeypatch):
    # installed but not importable: train must refuse a distilled agent before its teacher
    monkeypatch.setitem(__import__("sys").modules, "pysindy.optimizers", None)
    with pytest.raises(ImportError, match=r"pip install sparsepolicy\[distill\]"):
        require_method("stlsq")
    require_method("l0")  # needs no pysindy


def test_an_unknown_method_gets_one_message_wherever_it_is_checked(data):
    obs, actions, _, library, _ = data
    with pytest.raises(ValueError) as early:
        require_method("lasso")
    with pytest.raises(ValueError) as late:
        distill_policy(obs, actions, library, "lasso")
    assert (
        str(early.value) == str(late.value) == "method must be one of ['stlsq', 'l0']; got 'lasso'"
    )


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"obs": np.zeros(10)}, "obs must have shape"),
        ({"obs": np.full((10, 4), np.nan)}, "obs must be finite"),
        ({"obs": np.zeros((10, 3))}, "obs must have library.n_inputs=4"),
        ({"obs": "abc"}, "obs must be a numeric array"),
        ({"actions": np.zeros((9, 2))}, "same number of rows"),
        ({"actions": np.zeros((10, 0))}, "actions must have at least one column"),
        ({"actions": np.full((10, 2), 1.5)}, r"actions must be normalised to \[-1, 1\]"),
        ({"actions": np.full((10, 2), np.inf)}, "actions must be finite"),
        ({"library": "polynomial"}, "library must be a Library"),
        ({"method": "lasso"}, "method must be one of"),
        ({"holdout": 1.0}, "holdout"),
        ({"holdout": -0.1}, "holdout"),
        ({"action_clip": 0.0}, "action_clip"),
        ({"threshold": -1.0}, "threshold"),
        ({"l0_penalty": float("nan")}, "l0_penalty"),
        ({"seed": -1}, "seed"),
        ({"obs": np.zeros((1, 4)), "actions": np.zeros((1, 2))}, "too few"),
    ],
)
def test_bad_inputs_raise_naming_the_argument(change, match):
    args = {
        "obs": np.zeros((10, 4)),
        "actions": np.zeros((10, 2)),
        "library": PolynomialLibrary(4, 2),
        "method": "stlsq",
    } | change
    kwargs = {k: args.pop(k) for k in list(args) if k not in ("obs", "actions", "library")}
    with pytest.raises(ValueError, match=match):
        distill_policy(args["obs"], args["actions"], args["library"], **kwargs)
