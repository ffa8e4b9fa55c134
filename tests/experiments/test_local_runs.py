"""The local agents end to end: a run writes one law with its rule, that law is the scored
policy, pruning and law cards work on it, resume is exact, and the config checks its window."""

import json

import numpy as np
import pytest
import torch

from sparsepolicy.experiments import preset, train
from sparsepolicy.experiments.evaluate import evaluate_run, load_run_policy
from sparsepolicy.experiments.laws import run_law_cards
from sparsepolicy.experiments.runs import CsvLog
from sparsepolicy.experiments.train import prune_run
from sparsepolicy.policies.cards import KINDS

SMOKE = {"episodes": 16, "eval_every": 8, "checkpoint_every": 8}


@pytest.fixture(scope="module")
def local_run(tmp_path_factory):
    config = preset("smoke", "ks", agent="l0-local-td3", **SMOKE)
    return train(config, tmp_path_factory.mktemp("local") / "run")


def test_a_local_run_prints_one_law_and_scores_it(local_run):
    text = (local_run / "equations.txt").read_text()
    assert text.startswith("a_i = tanh(") and "one law for every actuator i = 1..8" in text
    assert "a1: mL1 = m8, m0 = m1, mR1 = m2" in text
    _, actor, config = load_run_policy(local_run, "final")
    assert type(actor).__name__ == "LocalPolynomialActor" and config.window == 3
    metrics = CsvLog(local_run / "metrics.csv", []).read()
    assert int(metrics[-1]["active_terms"]) == actor.active_terms().count <= 56
    # the law the file prints (collapsed through fc^2 + fs^2 = mu^2) and the law itself are
    # the policy that is evaluated
    obs = np.random.default_rng(0).normal(0, 1, (32, 9)).astype(np.float32)
    with torch.no_grad():
        expected = actor(torch.from_numpy(obs)).numpy()
    eqs = actor.equations(physical=config.pde_entry.pde.parameters.physical_scales)
    assert text.splitlines()[0] == str(eqs).splitlines()[0]
    physical = obs.astype(np.float64) * np.array([1.0] * 8 + [0.1])
    for simplified in (False, True):
        actions = eqs.to_callable(simplified=simplified)(physical)
        np.testing.assert_allclose(actions, expected, atol=1e-5)
    final = [r for r in CsvLog(local_run / "eval.csv", []).read() if int(r["episode"]) == 16]
    np.testing.assert_allclose(
        [float(r["return"]) for r in final],
        [r["return"] for r in evaluate_run(local_run)],
        rtol=1e-6,
    )


def test_a_local_run_prunes_to_a_budget_of_terms_in_total(local_run, tmp_path):
    pruned = prune_run(local_run, tmp_path / "pruned", terms=3, episodes=8)
    report = json.loads((pruned / "pruning.json").read_text())
    assert list(report["contributions"]) == ["a_i"]  # one law
    assert report["active_after"] <= 3 < report["active_before"]
    _, actor, _ = load_run_policy(pruned, "final")
    assert actor.is_pruned and actor.active_terms().count <= 3
    assert len(actor.equations().laws[0].terms) == actor.active_terms().count


def test_law_cards_of_a_local_run(local_run):
    (card,) = run_law_cards(local_run, "final")
    assert card.name == "a_i" and card.own == "m0"
    assert {t.kind for t in card.terms} <= set(KINDS)
    assert sum(t.share for t in card.terms) == pytest.approx(1.0)
    # the card shows the law as `equations` prints it, collapsed through fc^2 + fs^2 = mu^2
    # (this dense smoke law has terms that collapse), its table the learned terms
    _, actor, config = load_run_policy(local_run, "final")
    eqs = actor.equations(physical=config.pde_entry.pde.parameters.physical_scales)
    collapsed, learned = (eqs.latex(s).split(" \\\\\n")[0] for s in (True, False))
    assert card.latex == collapsed != learned
    assert len(card.terms) == actor.active_terms().count


def test_a_local_run_resumes_bit_identically(tmp_path):
    config = preset("smoke", "cdr", agent="l1-local-td3", **SMOKE)
    assert config.window == 4  # cdr's auto: two sensors on each side
    full = train(config, tmp_path / "full")
    part = tmp_path / "part"
    train(config, part, stop_after_rounds=1)
    train(config, part, resume=True)
    for name in ("metrics.csv", "eval.csv", "equations.txt"):
        assert (part / name).read_text() == (full / name).read_text()
    assert "a1: mL2 = m8, mL1 = m1, mR1 = m2, mR2 = m3" in (full / "equations.txt").read_text()


def test_the_local_window_is_checked_at_the_edge():
    with pytest.raises(ValueError, match=r"local_window must be 'auto' or an integer in"):
        preset("smoke", "ks", agent="l0-local-td3", local_window=0)


def test_the_local_window_flag_takes_a_number_or_auto():
    from sparsepolicy.cli import build_parser

    parser = build_parser()
    assert parser.parse_args(["train", "--local-window", "5"]).local_window == 5
    assert parser.parse_args(["train", "--local-window", "auto"]).local_window == "auto"


@pytest.mark.parametrize("agent", ["l0-local-td3", "l0-poly-td3"])
def test_the_parameter_degree_reaches_the_law_of_a_run(tmp_path, agent):
    from sparsepolicy.cli import build_parser

    assert build_parser().parse_args(["train", "--parameter-degree", "1"]).parameter_degree == 1
    config = preset("smoke", "ks", agent=agent, parameter_degree=1, episodes=8, eval_every=0)
    run = train(config, tmp_path / "run")
    _, actor, stored = load_run_policy(run, "final")
    assert stored.parameter_degree == 1
    names = actor.library.feature_names()
    assert len(names) == (40 if agent == "l0-local-td3" else 220 - 10)  # 10: mu^2, mu^3, m_i mu^2
    n_parameters = 2 if agent == "l0-local-td3" else 1  # fc, fs / mu: the last inputs
    assert actor.library.powers[:, -n_parameters:].sum(1).max() == 1
    assert {"mu", "m1 mu", "m1^2 mu"} <= set(names) or {"fc", "m0 fc", "m0^2 fc"} <= set(names)
    law = (run / "equations.txt").read_text()
    assert "mu^2" not in law and "fc^2" not in law and "fc fs" not in law


@pytest.mark.parametrize("agent", ["l0-local-ddpg", "l0-local-sac", "l1-local-ppo"])
def test_the_shared_law_trains_under_every_algorithm(tmp_path, agent):
    run = train(preset("smoke", "cdr", agent=agent, episodes=16, eval_every=0), tmp_path / "run")
    _, actor, _ = load_run_policy(run, "final")
    assert type(actor).__name__ == "LocalPolynomialActor"
    assert (run / "equations.txt").read_text().startswith("a_i = tanh(")
    obs = np.random.default_rng(0).normal(0, 1, (16, 11)).astype(np.float32)
    with torch.no_grad():
        expected = actor(torch.from_numpy(obs)).numpy()
    np.testing.assert_allclose(actor.equations().to_callable()(obs), expected, atol=1e-5)


def test_the_shared_laws_measured_actor_step_is_a_default_under_the_users_value():
    from sparsepolicy.cli import _train_config, build_parser

    assert preset("default", "ks", agent="l0-local-td3").td3.actor_lr == 1e-3
    assert preset("default", "ks", agent="l0-poly-td3").td3.actor_lr == 3e-4  # the paper's
    assert preset("default", "ks", agent="l1-local-td3").td3.actor_lr == 3e-4  # not measured
    explicit = preset("default", "ks", agent="l0-local-td3", td3={"actor_lr": 2e-4})
    assert explicit.td3.actor_lr == 2e-4
    args = build_parser().parse_args(["train", "--agent", "l0-local-td3", "--td3-actor-lr", "5e-4"])
    assert _train_config(args).td3.actor_lr == 5e-4
    args = build_parser().parse_args(["train", "--agent", "l0-local-td3"])
    assert _train_config(args).td3.actor_lr == 1e-3
