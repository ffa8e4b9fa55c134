"""Law cards and the frontier of a trained run; own sensors from the PDE's layout."""

import numpy as np
import pytest

from sparsepolicy.cli import main
from sparsepolicy.envs import pde_entry
from sparsepolicy.experiments import preset, train
from sparsepolicy.experiments.laws import frontier, own_sensors, run_law_cards


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    config = preset("smoke", "ks", episodes=16, prune={"terms": 4, "at_episode": 8})
    return train(config, tmp_path_factory.mktemp("laws") / "run")


def test_own_sensors_follow_the_layout():
    assert own_sensors(pde_entry("ks").pde) == list(range(8))  # collocated
    assert own_sensors(pde_entry("cdr").pde) == list(
        range(8)
    )  # actuator j peaks 12 points after sensor j


def test_cards_of_a_run_hold_its_law(run, capsys):
    cards = run_law_cards(run, "final")
    assert [c.name for c in cards] == [f"a{j + 1}" for j in range(8)]
    assert [c.own for c in cards] == [f"m{j + 1}" for j in range(8)]
    for card in cards:
        assert 1 <= len(card.terms) <= 4
        assert sum(t.share for t in card.terms) == pytest.approx(1.0)
    assert main(["equations", str(run), "--card"]) == 0
    out = capsys.readouterr().out
    assert out.count("(own sensor `m") == 8 and "| kind | share |" in out


def test_frontier_prunes_without_retraining(run):
    rows = frontier(run, budgets=(1, 2, None), which="final")
    terms = {r["budget"]: r["terms"] for r in rows}
    assert terms[1] <= 8 and terms[1] <= terms[2] <= terms["all"] <= 32
    sets = {(r["set"], r["noise"]) for r in rows}
    assert ("validation", 0.0) in sets and ("extrapolation", 0.25) in sets
    assert all(np.isfinite(r["c1"]) for r in rows)


def test_a_network_has_no_card(tmp_path):
    dense = train(preset("smoke", "ks", agent="td3", episodes=8), tmp_path / "td3")
    with pytest.raises(ValueError, match="neural network"):
        run_law_cards(dense)
