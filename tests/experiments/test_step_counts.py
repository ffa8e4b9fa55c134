"""Every run logs the control steps it took, cumulatively: real ones (learning and selection on
the true env; the test sets are not counted) and model ones (inside an identified model)."""

import csv
import dataclasses
import json

import pytest
import torch

from sparsepolicy.envs import registry as registry_module
from sparsepolicy.experiments.config import preset
from sparsepolicy.experiments.train import train


def metrics(run):
    with open(run / "metrics.csv") as f:
        return list(csv.DictReader(f))


def validation_episodes(run):
    with open(run / "eval.csv") as f:
        return [r for r in csv.DictReader(f) if r["set"] == "validation"]


@pytest.mark.parametrize("agent", ["l0-poly-td3", "l0-local-apg"])
def test_real_steps_count_learning_and_validation_and_nothing_else(tmp_path, agent):
    config = preset("smoke", "cdr", agent=agent, episodes=16, eval_every=8, validation_episodes=3)
    run = train(config, tmp_path / "run")
    rows = metrics(run)
    learning = 0
    for row in rows:
        learning += int(row["env_steps"])
        # this row's evaluations come after it: only the earlier ones' validation counts
        earlier = [v for v in validation_episodes(run) if int(v["episode"]) < int(row["episode"])]
        assert int(row["real_steps"]) == learning + 50 * len(earlier)
        assert int(row["model_steps"]) == 0
    assert validation_episodes(run) and len(validation_episodes(run)) % 3 == 0


def test_a_run_inside_a_model_counts_its_steps_as_model_steps(tmp_path, monkeypatch):
    monkeypatch.setattr(registry_module, "_REGISTRY", dict(registry_module._REGISTRY))
    from sparsepolicy.experiments.identify import identify, register_model

    identification = identify("ks", 2000)
    register_model(identification.fit.pde, "ks")
    run = train(preset("smoke", "ks-model", agent="l0-poly-td3", episodes=16), tmp_path / "m")
    rows = metrics(run)
    assert {int(r["real_steps"]) for r in rows} == {identification.real_steps}
    assert int(rows[-1]["model_steps"]) == sum(int(r["env_steps"]) for r in rows) > 0


def test_a_resumed_run_counts_as_the_uninterrupted_one(tmp_path):
    config = preset("smoke", "cdr", agent="l0-poly-td3", episodes=24, eval_every=8)
    whole = train(config, tmp_path / "whole")
    part = tmp_path / "part"
    train(config, part, stop_after_rounds=2)
    # a checkpoint from before the counts existed: they are read back from the logs
    state = torch.load(part / "checkpoint.pt", weights_only=True)
    state.pop("steps")
    torch.save(state, part / "checkpoint.pt")
    train(config, part, resume=True)
    assert (part / "metrics.csv").read_text() == (whole / "metrics.csv").read_text()


def test_the_model_based_agent_identifies_then_learns_inside_and_is_scored_on_the_pde(
    tmp_path, monkeypatch
):
    from sparsepolicy.experiments.evaluate import evaluate_run, zero_action_rows

    monkeypatch.setattr(registry_module, "_REGISTRY", dict(registry_module._REGISTRY))
    config = preset("default", "ks", agent="l0-local-model-apg", episodes=18, eval_episodes=2)
    assert config.model_substeps == "auto"
    config = dataclasses.replace(config, model_substeps=5)
    run = train(config, tmp_path / "run")
    assert json.loads((run / "model.json").read_text())["model"]["substeps"] == 5
    rows = metrics(run)
    assert {int(r["real_steps"]) for r in rows} == {1998}  # the identification's, no more
    assert int(rows[-1]["model_steps"]) == 18 * 250  # its validation comes after the row
    # the test sets in eval.csv were scored on the true KS: the final law scores the same
    with open(run / "eval.csv") as f:
        logged = [r for r in csv.DictReader(f) if r["set"] != "validation"]
    again = [r for r in evaluate_run(run, which="final") if r["set"] != "validation"]
    assert [float(r["c1"]) for r in logged] == pytest.approx([r["c1"] for r in again])
    # and it learned: far below the uncontrolled KS on the same sets
    zero = [r["c1"] for r in zero_action_rows(config) if r["set"] != "validation"]
    learned = [r["c1"] for r in again]
    assert sum(learned) < 0.3 * sum(zero), (learned, zero)


def test_the_real_steps_figure_puts_the_model_based_law_at_its_model_s_cost(tmp_path, monkeypatch):
    from sparsepolicy.envs import pde_entry
    from sparsepolicy.experiments import figures

    monkeypatch.setattr(registry_module, "_REGISTRY", dict(registry_module._REGISTRY))
    for agent in ("l0-local-apg", "l0-local-model-apg"):
        for seed in (1, 7):
            config = preset("smoke", "ks", agent=agent, seed=seed, eval_episodes=2)
            train(config, tmp_path / "ks" / agent / f"seed-{seed}")
    paths = figures.real_steps(tmp_path, pde_entry("ks"), tmp_path / "fig" / "real_steps")
    assert [p.suffix for p in paths] == [".png", ".pdf"]
    with open(paths[0].with_suffix(".csv")) as f:
        rows = list(csv.DictReader(f))
    model = {float(r["real_steps"]) for r in rows if r["agent"] == "l0-local-model-apg"}
    native = {float(r["real_steps"]) for r in rows if r["agent"] == "l0-local-apg"}
    assert model == {1998.0}  # what its model cost, however long it trained inside
    assert native == {2 * 18 * 25.0}  # its two smoke rounds of 18 episodes of 25 steps
    assert {r["set"] for r in rows} == {"interpolation", "extrapolation"}
