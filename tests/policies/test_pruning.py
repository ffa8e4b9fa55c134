"""Pruning to a term budget: the law is the policy, the budget is exact, pruned terms stay dead."""

import json

import numpy as np
import pytest
import torch
from safetensors import safe_open

from sparsepolicy.policies import (
    PolynomialLibrary,
    SparsePolynomialActor,
    budget_mask,
    distill_policy,
    greedy_mask,
    load_actor,
    prune,
    save_actor,
    term_contributions,
)
from sparsepolicy.policies.io import _save

NAMES = ["m1", "m2", "m3", "mu"]


def random_actor(sparsity: str, seed: int = 0) -> SparsePolynomialActor:
    """A 4-input, 3-actuator cubic actor with O(0.1) coefficients and random gates (L0)."""
    torch.manual_seed(seed)
    actor = SparsePolynomialActor(4, 3, PolynomialLibrary(4, 3, NAMES), sparsity=sparsity)
    with torch.no_grad():
        actor.dictionary.xi.normal_(0, 0.1)
        if sparsity == "l0":
            actor.dictionary.gate.log_alpha.uniform_(-4, 4)
    return actor.eval()


def states(n: int = 512, seed: int = 1) -> torch.Tensor:
    return torch.from_numpy(np.random.default_rng(seed).normal(0, 0.8, (n, 4))).float()


def assert_law_is_policy(actor: SparsePolynomialActor) -> None:
    obs = states(256, seed=7)
    with torch.no_grad():
        expected = actor.eval()(obs).double().numpy()
    law = actor.equations().to_callable()
    np.testing.assert_allclose(law(obs.double().numpy()), expected, rtol=0, atol=2e-6)
    n_terms = sum(len(law.terms) for law in actor.equations().laws)
    assert n_terms == actor.active_terms().count


@pytest.mark.parametrize("sparsity", ["l0", "l1", "none"])
def test_the_printed_law_is_the_policy_before_and_after_pruning_and_saving(tmp_path, sparsity):
    actor = random_actor(sparsity)
    assert_law_is_policy(actor)
    prune(actor, states(), terms=4)
    assert actor.is_pruned
    assert_law_is_policy(actor)
    loaded = load_actor(save_actor(actor, tmp_path / "a.safetensors"))
    assert loaded.is_pruned
    assert_law_is_policy(loaded)
    assert str(loaded.equations()) == str(actor.equations())


def test_the_distilled_law_is_the_policy():
    obs = states(2000).numpy()
    teacher = np.tanh(np.stack([obs[:, 0] - 0.5 * obs[:, 1] * obs[:, 3], 0.3 * obs[:, 2] ** 3], 1))
    law, _ = distill_policy(obs, teacher, PolynomialLibrary(4, 3, NAMES), method="l0")
    assert_law_is_policy(law)


@pytest.mark.parametrize(("per", "expected"), [("actuator", [5, 5, 5]), ("total", None)])
def test_pruning_keeps_exactly_the_budget(per, expected):
    actor = random_actor("none")
    prune(actor, states(), terms=5, per=per)
    mask = actor.active_terms().mask
    if expected is None:
        assert int(mask.sum()) == 5
    else:
        assert mask.sum(dim=0).tolist() == expected


def test_a_budget_larger_than_the_active_terms_keeps_them_all():
    actor = random_actor("l0")
    before = actor.active_terms()
    prune(actor, states(), terms=10_000)
    assert torch.equal(actor.active_terms().mask, before.mask)


def test_contribution_ranks_by_rms_size_not_by_raw_coefficient():
    library = PolynomialLibrary(1, 3, ["m"])
    actor = SparsePolynomialActor(1, 1, library, sparsity="none", init_bound=0.0)
    with torch.no_grad():  # features 1, m, m^2, m^3
        actor.dictionary.xi[:, 0] = torch.tensor([0.0, 0.5, 0.0, 0.1])
    big_states = torch.full((10, 1), 3.0)  # m^3 = 27: 0.1 m^3 = 2.7 beats 0.5 m = 1.5
    contributions = term_contributions(actor, big_states)
    np.testing.assert_allclose(contributions[:, 0].numpy(), [0.0, 1.5, 0.0, 2.7], rtol=1e-6)
    prune(actor, big_states, terms=1)
    assert str(actor.equations()) == "a1 = tanh(0.100 m^3)"


def test_fine_tuning_never_revives_a_pruned_term_and_has_no_penalty():
    actor = random_actor("l0").train()
    prune(actor, states(), terms=3)
    kept = actor.active_terms().mask.clone()
    assert float(actor.regularization_loss()) == 0.0
    optimizer = torch.optim.Adam(actor.parameters(), lr=1e-2)
    target = torch.ones(512, 3)
    for _ in range(50):
        optimizer.zero_grad()
        (actor(states()) - target).square().mean().backward()
        optimizer.step()
    assert torch.equal(actor.active_terms().mask, kept)
    assert torch.equal(actor.dictionary.coefficients() != 0, kept)
    with torch.no_grad():  # training mode uses the same fixed support: no gate samples
        assert torch.equal(actor.train()(states()), actor.eval()(states()))


def test_pruning_keeps_the_kept_terms_test_time_values():
    actor = random_actor("l0")
    before = actor.dictionary.coefficients()
    prune(actor, states(), terms=6)
    after = actor.dictionary.coefficients()
    kept = after != 0
    assert torch.equal(after[kept], before[kept])


def test_budget_mask_validation_and_ties():
    contributions = torch.tensor([[1.0, 0.0], [1.0, 2.0], [0.5, 0.0]])
    assert budget_mask(contributions, 1).tolist() == [[True, False], [False, True], [False, False]]
    assert budget_mask(contributions, 3).tolist() == [[True, False], [True, True], [True, False]]
    with pytest.raises(ValueError, match="terms"):
        budget_mask(contributions, 0)
    with pytest.raises(ValueError, match="per"):
        budget_mask(contributions, 2, per="sensor")
    with pytest.raises(ValueError, match="states"):
        term_contributions(random_actor("l0"), torch.zeros(4, 2))
    with pytest.raises(ValueError, match="SparseDictionary"):
        term_contributions(torch.nn.Linear(2, 2), torch.zeros(4, 2))


def test_a_file_written_before_masks_existed_loads_unpruned(tmp_path):
    actor = random_actor("l0")
    path = save_actor(actor, tmp_path / "a.safetensors")
    with safe_open(path, framework="pt") as f:
        header = f.metadata()
        tensors = {k: f.get_tensor(k) for k in f.keys() if "mask" not in k}
    _save(path, "actor", json.loads(header["config"]), tensors)
    loaded = load_actor(path)
    assert not loaded.is_pruned
    assert torch.equal(loaded.dictionary.coefficients(), actor.dictionary.coefficients())


def test_greedy_refit_lets_the_kept_terms_carry_what_correlated_dropped_terms_did():
    library = PolynomialLibrary(1, 3, ["m"])
    states = torch.linspace(-1, 1, 201).unsqueeze(1)
    outputs = []
    for selection in ("contribution", "greedy"):
        actor = SparsePolynomialActor(1, 1, library, sparsity="none", init_bound=0.0)
        with torch.no_grad():  # m and m^3 correlate strongly on [-1, 1]
            actor.dictionary.xi[:, 0] = torch.tensor([0.0, 1.0, 0.0, 0.5])
        with torch.no_grad():
            full = actor.preactivation(states)
        prune(actor, states, terms=1, selection=selection)
        assert str(actor.equations()).startswith("a1 = tanh(") and actor.active_terms().count == 1
        with torch.no_grad():
            outputs.append((actor.preactivation(states) - full).square().mean().item())
        if selection == "greedy":  # least squares of m + 0.5 m^3 on m over [-1, 1]: 1.3
            assert actor.dictionary.xi[1, 0].item() == pytest.approx(1.3, rel=0.01)
    assert outputs[1] < 0.2 * outputs[0]


def test_greedy_selection_skips_a_redundant_term():
    """On m, mu uniform in [-1, 1], m - 0.8 m^3 + 0.3 mu: m^3 has the larger share of the two
    smaller terms (0.30 against 0.17), but it correlates with m at 0.92, so once m is in it
    explains less of the rest (variance 0.015) than mu (0.03)."""
    library = PolynomialLibrary(2, 3, ["m", "mu"])
    names = library.feature_names()
    actor = SparsePolynomialActor(2, 1, library, sparsity="none", init_bound=0.0)
    with torch.no_grad():
        for name, value in {"m": 1.0, "m^3": -0.8, "mu": 0.3}.items():
            actor.dictionary.xi[names.index(name), 0] = value
    rng = np.random.default_rng(0)
    states = torch.from_numpy(rng.uniform(-1, 1, (2000, 2)))
    assert budget_mask(term_contributions(actor, states), 2)[names.index("m^3"), 0]
    keep = greedy_mask(actor, states, 2)
    assert {names[f] for f in torch.nonzero(keep[:, 0]).flatten()} == {"m", "mu"}
    with pytest.raises(ValueError, match="per actuator"):
        prune(actor, states, 2, per="total", selection="greedy")
    with pytest.raises(ValueError, match="selection"):
        prune(actor, states, 2, selection="best")
