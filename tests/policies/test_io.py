"""Saving and loading: JSON config plus tensors, round trips, and clear errors on bad files."""

import json
import os

import numpy as np
import pytest
import safetensors.torch
import torch
from layouts import ring_layout
from safetensors import safe_open

from sparsepolicy.policies import (
    ACTORS,
    PolynomialLibrary,
    SparsePolynomialActor,
    SparsePolynomialRegressor,
    load_actor,
    load_regressor,
    make_actor,
    save_actor,
    save_regressor,
)

NAMES = ["m1", "m2", "m3", "mu"]


def trained_like(kind: str, **kwargs):
    """An actor whose parameters are far from their initial values (some gates off)."""
    torch.manual_seed(0)
    if kind == "sparse_polynomial":
        kwargs.setdefault("library", PolynomialLibrary(4, 3, NAMES))
    if kind == "local_polynomial":
        kwargs.update(ring_layout(3))
    actor = make_actor(kind, obs_dim=4, act_dim=3, action_scale=0.25, **kwargs)
    with torch.no_grad():
        for p in actor.parameters():
            p.normal_(0, 0.3)
        if hasattr(actor, "dictionary") and actor.dictionary.gate is not None:
            actor.dictionary.gate.log_alpha.uniform_(-6, 6)
    return actor.eval()


ACTOR_CASES = [
    ("mlp", {}),
    ("sparse_polynomial", {"sparsity": "l0"}),
    ("sparse_polynomial", {"sparsity": "l1"}),
    ("sparse_polynomial", {"sparsity": "none"}),
    ("local_polynomial", {"sparsity": "l0"}),
    ("local_polynomial", {"sparsity": "l1"}),
]


@pytest.mark.parametrize(("kind", "kwargs"), ACTOR_CASES)
def test_actor_round_trip(tmp_path, kind, kwargs):
    actor = trained_like(kind, **kwargs)
    path = save_actor(actor, tmp_path / "actor.safetensors")
    loaded = load_actor(path)
    assert type(loaded) is ACTORS[kind] and not loaded.training
    assert loaded.config() == actor.config()
    obs = torch.randn(32, 4)
    with torch.no_grad():
        assert torch.equal(loaded(obs), actor(obs))
    assert os.listdir(tmp_path) == ["actor.safetensors"]  # no temporary file left behind


@pytest.mark.parametrize("sparsity", ["l0", "l1", "none"])
def test_exported_law_survives_the_round_trip(tmp_path, sparsity):
    actor = trained_like("sparse_polynomial", sparsity=sparsity).double()
    loaded = load_actor(save_actor(actor, tmp_path / "a.safetensors"))
    assert loaded.dictionary.xi.dtype == torch.float64
    obs = np.random.default_rng(0).normal(size=(128, 4))
    with torch.no_grad():
        expected = actor(torch.from_numpy(obs)).numpy()
    for policy in (actor, loaded):
        law = policy.equations().to_callable()
        np.testing.assert_allclose(law(obs), expected, atol=1e-6)
    assert str(loaded.equations()) == str(actor.equations())


def test_file_holds_json_config_and_tensors(tmp_path):
    path = save_actor(trained_like("sparse_polynomial"), tmp_path / "a.safetensors")
    with safe_open(path, framework="pt") as f:
        metadata = f.metadata()
        assert sorted(f.keys()) == [
            "dictionary.gate.log_alpha",
            "dictionary.mask",
            "dictionary.mask_fixed",
            "dictionary.xi",
        ]
    config = json.loads(metadata["config"])
    assert config["name"] == "sparse_polynomial"
    assert config["config"]["library"]["input_names"] == NAMES


def test_overwrite_is_atomic_replace(tmp_path):
    path = tmp_path / "a.safetensors"
    save_actor(trained_like("mlp"), path)
    save_actor(trained_like("sparse_polynomial"), path)
    assert isinstance(load_actor(path), SparsePolynomialActor)
    assert os.listdir(tmp_path) == ["a.safetensors"]


def test_regressor_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    x = rng.normal(size=(80, 2))
    y = np.stack([1 + 2 * x[:, 0] * x[:, 1], x[:, 1] ** 2], axis=1)
    model = SparsePolynomialRegressor(degree=2, input_names=["a", "b"], max_iter=300).fit(x, y)
    loaded = load_regressor(save_regressor(model, tmp_path / "r.safetensors"))
    np.testing.assert_array_equal(loaded.coef_, model.coef_)
    np.testing.assert_array_equal(loaded.predict(x), model.predict(x))
    assert loaded.get_params() == model.get_params()
    assert str(loaded.equations()) == str(model.equations())


@pytest.fixture
def saved(tmp_path):
    return save_actor(trained_like("sparse_polynomial"), tmp_path / "a.safetensors")


def test_truncated_file(saved):
    data = saved.read_bytes()
    for cut in (4, 100, len(data) - 8):
        saved.write_bytes(data[:cut])
        with pytest.raises(ValueError, match=r"a\.safetensors.*(truncated|corrupt)"):
            load_actor(saved)


def test_tampered_tensor_bytes(saved):
    data = bytearray(saved.read_bytes())
    data[-3] ^= 0xFF  # inside the last tensor
    saved.write_bytes(bytes(data))
    with pytest.raises(ValueError, match=r"a\.safetensors.*checksum"):
        load_actor(saved)


def test_tampered_config(saved):
    with safe_open(saved, framework="pt") as f:
        metadata = f.metadata()
        tensors = {k: f.get_tensor(k) for k in f.keys()}
    config = json.loads(metadata["config"])
    config["config"]["action_scale"] = 100.0
    metadata["config"] = json.dumps(config, sort_keys=True)
    saved.write_bytes(safetensors.torch.save(tensors, metadata=metadata))
    with pytest.raises(ValueError, match="checksum"):
        load_actor(saved)


def test_not_a_sparsepolicy_file(tmp_path):
    path = tmp_path / "plain.safetensors"
    path.write_bytes(safetensors.torch.save({"w": torch.zeros(2)}))
    with pytest.raises(ValueError, match=r"plain\.safetensors.*not a sparsepolicy"):
        load_actor(path)


def test_wrong_kind(tmp_path):
    x = np.random.default_rng(0).normal(size=(10, 2))
    model = SparsePolynomialRegressor(degree=1, max_iter=5).fit(x, x[:, 0])
    path = save_regressor(model, tmp_path / "r.safetensors")
    with pytest.raises(ValueError, match="saved 'regressor', expected 'actor'"):
        load_actor(path)


def test_missing_file_and_bad_inputs(tmp_path):
    with pytest.raises(FileNotFoundError):
        load_actor(tmp_path / "nothing.safetensors")
    with pytest.raises(ValueError, match="actor must be"):
        save_actor(torch.nn.Linear(2, 2), tmp_path / "x.safetensors")
    with pytest.raises(ValueError, match="not fitted"):
        save_regressor(SparsePolynomialRegressor(), tmp_path / "r.safetensors")


def test_every_single_byte_corruption_is_caught_or_harmless(tmp_path):
    torch.manual_seed(0)
    actor = SparsePolynomialActor(2, 1, PolynomialLibrary(2, 1)).eval()
    path = save_actor(actor, tmp_path / "a.safetensors")
    data = path.read_bytes()
    obs = torch.randn(4, 2)
    caught = 0
    for i in range(len(data)):
        corrupt = bytearray(data)
        corrupt[i] ^= 0x01
        path.write_bytes(bytes(corrupt))
        try:
            loaded = load_actor(path)
        except ValueError as err:
            assert "a.safetensors" in str(err)
            caught += 1
            continue
        # Only bytes that carry no information (e.g. JSON header padding) may be flipped unnoticed.
        assert loaded.config() == actor.config()
        with torch.no_grad():
            assert torch.equal(loaded(obs), actor(obs))
    assert caught > 0.9 * len(data)
