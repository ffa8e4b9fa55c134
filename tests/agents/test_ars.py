"""Random search (ARS) over a sparse law's coefficients: the batched laws are the actor's, a step
climbs a known objective, the proximal step makes exact zeros, a pruned law keeps its support,
a run learns on KS and resumes bit for bit."""

import copy
import csv

import numpy as np
import pytest
import torch

from sparsepolicy.agents import ARS, ARSConfig
from sparsepolicy.envs import local_actor_layout, pde_entry
from sparsepolicy.experiments import preset, train
from sparsepolicy.experiments.config import AGENTS
from sparsepolicy.policies import PolynomialLibrary, make_actor


def local_law(sparsity="l1"):
    pde = pde_entry("ks").pde
    torch.manual_seed(0)
    actor = make_actor(
        "local_polynomial",
        obs_dim=pde.n_sensors + 1,
        act_dim=pde.n_actuators,
        **local_actor_layout(pde, 3),
        sparsity=sparsity,
    )
    with torch.no_grad():
        actor.dictionary.xi.normal_(0.0, 0.2)
    return actor


def poly_law():
    torch.manual_seed(0)
    actor = make_actor(
        "sparse_polynomial", obs_dim=4, act_dim=3, library=PolynomialLibrary(4, 2), sparsity="l1"
    )
    with torch.no_grad():
        actor.dictionary.xi.normal_(0.0, 0.2)
    return actor


@pytest.mark.parametrize("build", [local_law, poly_law], ids=["local", "poly"])
def test_the_batched_laws_are_the_actor_under_each_rows_coefficients(build):
    actor = build().eval()
    obs = torch.randn(6, actor.obs_dim)
    xi = actor.dictionary.xi.detach()
    same = xi.expand(6, *xi.shape)
    torch.testing.assert_close(actor.forward_with(obs, same), actor(obs), rtol=1e-6, atol=1e-7)
    other = torch.randn_like(xi)
    moved = copy.deepcopy(actor)  # the actor with row 2's coefficients
    with torch.no_grad():
        moved.dictionary.xi.copy_(other)
        expected = moved(obs[2:3])
    rows = torch.stack([xi, xi, other, xi, xi, xi])
    torch.testing.assert_close(actor.forward_with(obs, rows)[2:3], expected, rtol=1e-6, atol=1e-7)


def agent(config=None, actor=None):
    actor = actor or poly_law()
    return ARS(actor, actor.obs_dim, actor.act_dim, config or ARSConfig())


def test_random_search_climbs_a_quadratic_to_its_top():
    """Returns R(W) = -|W - W*|^2 of each round's laws: the steps reach W*, to a floor that
    shrinks with the step (a normalised step of fixed size wanders by about that size)."""
    torch.manual_seed(5)
    target = torch.randn_like(poly_law().dictionary.xi) * 0.3
    distances = []
    for step_size, rounds in ((0.02, 600), (0.01, 1500)):
        ars = agent(ARSConfig(directions=16, top_directions=8, step_size=step_size, noise_std=0.02))
        rng = np.random.default_rng(0)
        start = float((ars.coefficients.detach() - target).norm())
        for _ in range(rounds):
            deltas = ars.directions(rng)
            laws = ars.round_weights(deltas, per_direction=1)
            ars.update(-((laws - target) ** 2).sum(dim=(1, 2)).numpy(), deltas)
        distances.append(float((ars.coefficients.detach() - target).norm()) / start)
        assert ars.updates == rounds
    assert distances[0] < 0.06 and distances[1] < 0.5 * distances[0]


def test_the_proximal_step_makes_exact_zeros_and_a_pruned_law_keeps_its_support():
    ars = agent(ARSConfig(shrinkage=0.05))
    rng = np.random.default_rng(1)
    deltas = ars.directions(rng)
    before = ars.coefficients.detach().clone()
    returns = rng.normal(size=2 * ars.config.directions)
    ars.update(returns, deltas)
    after = ars.coefficients.detach()
    assert (after == 0).sum() > (before == 0).sum()
    assert torch.all(after.abs() < (before.abs() + 1.0))  # moved, not blown up
    pruned = poly_law()
    keep = torch.zeros_like(pruned.dictionary.xi, dtype=torch.bool)
    keep[:5, 0] = True
    pruned.fix_mask(keep)
    ars = agent(ARSConfig(), pruned)
    deltas = ars.directions(rng)
    assert np.all(deltas[:, ~keep.numpy()] == 0)
    ars.update(rng.normal(size=2 * ars.config.directions), deltas)
    assert torch.all(ars.coefficients[~keep] == 0) and torch.any(ars.coefficients[keep] != 0)


def test_ars_trains_laws_without_gates_only_and_its_agents_are_the_l1_laws():
    assert [a for a in AGENTS if a.endswith("-ars")] == ["l1-poly-ars", "l1-local-ars"]
    with pytest.raises(ValueError, match="without gates"):
        agent(actor=local_law("l0"))
    with pytest.raises(
        ValueError, match=r"num_envs must be a multiple of 2 x ars\.directions = 16"
    ):
        preset("default", "ks", agent="l1-local-ars", num_envs=20)


def _c1(run, episode, which="validation"):
    rows = [r for r in csv.DictReader(open(run / "eval.csv")) if r["set"] == which]
    return np.mean([float(r["c1"]) for r in rows if int(r["episode"]) == episode])


def search_config(**overrides):
    """A short search on KS: 8 rounds of 144 50-step episodes, evaluated on 200 steps."""
    settings = dict(
        episodes=144 * 8,
        eval_every=144 * 4,
        checkpoint_every=144 * 4,
        max_episode_steps=200,
        eval_episodes=2,
        validation_episodes=4,
        ars={"horizon": 50, "step_size": 0.05},
    )
    return preset("default", "ks", agent="l1-local-ars", **{**settings, **overrides})


def test_a_search_run_learns_a_law_on_ks_and_resumes_bit_for_bit(tmp_path):
    config = search_config()
    reference = train(config, tmp_path / "reference")
    zero = train(
        search_config(episodes=144, eval_every=144, ars={"step_size": 1e-9}), tmp_path / "zero"
    )
    # the near-zero law (the actor starts within 1e-3 of zero) against the searched one
    assert _c1(reference, 144 * 8) < 0.5 * _c1(zero, 144)
    run = train(config, tmp_path / "run", stop_after_rounds=4)
    train(config, run, resume=True)
    for name in ("metrics.csv", "eval.csv", "actor.safetensors", "equations.txt"):
        assert (run / name).read_bytes() == (reference / name).read_bytes(), name
