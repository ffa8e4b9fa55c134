"""Pruning inside a run and of a finished run: exact budgets, honest selection, exact resume."""

import json

import numpy as np
import pytest
import torch

from sparsepolicy.cli import main
from sparsepolicy.experiments import preset, train
from sparsepolicy.experiments.config import read_run_config
from sparsepolicy.experiments.evaluate import load_run_policy, selected_episode
from sparsepolicy.experiments.runlog import EVAL_COLUMNS
from sparsepolicy.experiments.runs import CsvLog, load_checkpoint, save_checkpoint
from sparsepolicy.experiments.train import prune_run, pruned_config
from sparsepolicy.policies import load_actor

KS = {"episodes": 32, "eval_every": 8, "checkpoint_every": 8}
PRUNED = {**KS, "prune": {"terms": 3, "at_episode": 16}}
FILES = ("metrics.csv", "eval.csv", "equations.txt", "equations_selected.txt", "pruning.json")
FILES += ("actor.safetensors", "actor_selected.safetensors")  # every file a run writes


def law_terms(run_dir, which="final"):
    _, actor, _ = load_run_policy(run_dir, which)
    return actor, actor.active_terms().mask.sum(dim=0).tolist()


@pytest.fixture(scope="module")
def pruned(tmp_path_factory):
    return train(preset("smoke", "ks", **PRUNED), tmp_path_factory.mktemp("pruned") / "run")


def test_a_pruned_run_keeps_exactly_the_budget_and_its_law_is_its_policy(pruned):
    for which in ("final", "selected"):
        actor, per_actuator = law_terms(pruned, which)
        assert actor.is_pruned
        assert max(per_actuator) <= 3 and sum(per_actuator) >= 8  # 3 of ~220 where active
        obs = np.random.default_rng(0).normal(0, 1, (64, 9)).astype(np.float32)
        with torch.no_grad():
            expected = actor(torch.from_numpy(obs)).numpy()
        np.testing.assert_allclose(actor.equations().to_callable()(obs), expected, atol=1e-5)
    report = json.loads((pruned / "pruning.json").read_text())
    assert report["episode"] == 16 and report["terms"] == 3
    assert report["active_after"] == sum(law_terms(pruned)[1]) < report["active_before"]
    metrics = CsvLog(pruned / "metrics.csv", []).read()
    assert [int(r["active_terms"]) for r in metrics][-2:] == [report["active_after"]] * 2


def test_fine_tuning_never_revives_a_pruned_term(pruned):
    final, _ = law_terms(pruned, "final")
    selected, _ = law_terms(pruned, "selected")
    kept = json.loads((pruned / "pruning.json").read_text())["contributions"]
    names = final.library.feature_names()
    for j, law in enumerate(final.equations().laws):
        active = {names[f] for f in np.flatnonzero(final.active_terms().mask[:, j].numpy())}
        assert active <= set(kept[law.name])
    assert (selected.active_terms().mask <= final.dictionary.mask).all()


def test_selection_only_considers_the_pruned_law(pruned):
    rows = CsvLog(pruned / "eval.csv", EVAL_COLUMNS).read()
    assert {int(r["episode"]) for r in rows} == {8, 16, 24, 32}
    assert selected_episode(rows, preset("smoke", "ks", **PRUNED)) in (24, 32)


def test_resume_inside_the_fine_tuning_stage_is_byte_identical(tmp_path, pruned):
    config = preset("smoke", "ks", **PRUNED)
    train(config, tmp_path / "run", stop_after_rounds=3)  # checkpoint at 24, after pruning
    train(config, tmp_path / "run", resume=True)
    for name in FILES:
        assert (tmp_path / "run" / name).read_bytes() == (pruned / name).read_bytes(), name


def test_prune_of_a_finished_run_is_the_run_it_would_have_been(tmp_path, pruned):
    source = train(preset("smoke", "ks", **{**KS, "episodes": 16}), tmp_path / "source")
    before = (source / "eval.csv").read_bytes()
    out = prune_run(source, tmp_path / "pruned", terms=3, episodes=16)
    for name in FILES:
        assert (out / name).read_bytes() == (pruned / name).read_bytes(), name
    assert load_actor(out / "actor.safetensors").is_pruned
    assert (source / "eval.csv").read_bytes() == before  # the source is left alone
    # stopped inside the fine-tuning, then `prune --resume`: the same files
    again = tmp_path / "again"
    train(pruned_config(read_run_config(source), 3, 16), again, source=source, stop_after_rounds=1)
    command = ["prune", str(source), "--terms", "3", "--episodes", "16", "--out", str(again)]
    assert main([*command, "--quiet"]) == 2  # a run is there: resume it or pick a new --out
    assert main([*command, "--resume", "--quiet"]) == 0
    for name in FILES:
        assert (again / name).read_bytes() == (pruned / name).read_bytes(), name


def test_gradual_pruning_halves_the_budget_step_by_step_and_resumes_exactly(tmp_path):
    config = preset("smoke", "ks", **{**KS, "prune": {"terms": 2, "at_episode": 8, "steps": 2}})
    assert config.prune_schedule == ((1, 4), (2, 2))  # rounds of 8 episodes: 4 at 8, 2 at 16
    run = train(config, tmp_path / "run")
    steps = json.loads((run / "pruning.json").read_text())["steps"]
    assert [(s["episode"], s["terms"]) for s in steps] == [(8, 4), (16, 2)]
    first, second = ({(a, t) for a, law in s["contributions"].items() for t in law} for s in steps)
    assert second <= first and len(first) > len(second) > 0  # narrowed, nothing revived
    assert max(law_terms(run)[1]) <= 2
    rows = CsvLog(run / "eval.csv", EVAL_COLUMNS).read()
    assert selected_episode(rows, config) in (24, 32)  # the law at its final budget only
    # interrupted between the steps, and once more right before the second one
    for stop in (1, 2):
        again = tmp_path / f"again-{stop}"
        train(config, again, stop_after_rounds=stop)
        train(config, again, resume=True)
        for name in FILES:
            assert (again / name).read_bytes() == (run / name).read_bytes(), name
    with pytest.raises(ValueError, match=r"prune\.at_episode .* per step \(prune\.steps=3\)"):
        preset("smoke", "ks", **{**KS, "prune": {"terms": 2, "at_episode": 16, "steps": 3}})
    with pytest.raises(ValueError, match=r"prune\.steps"):
        preset("smoke", "ks", **{**KS, "prune": {"terms": 2, "at_episode": 8, "steps": 0}})


def test_l0_penalty_continuation_ramps_to_the_pruning_step_and_resumes_exactly(tmp_path):
    ramp = {"l0_penalty": 1e-3, "l0_penalty_growth": 100.0, "warmup_episodes": 8}
    pruned = preset("smoke", "ks", **PRUNED, **ramp)
    # geometric from the end of the warm-up (episode 8) to the pruning step (episode 16)
    assert [pruned.l0_penalty_at(e) for e in (0, 8, 12, 16, 32)] == pytest.approx(
        [1e-3, 1e-3, 1e-2, 1e-1, 1e-1]
    )
    config = preset("smoke", "ks", **KS, **ramp)  # no pruning: the ramp ends at episode 32
    assert config.l0_penalty_at(20) == pytest.approx(1e-2)
    run = train(config, tmp_path / "run")
    again = tmp_path / "again"
    train(config, again, stop_after_rounds=2)  # checkpoint at 16, inside the ramp
    train(config, again, resume=True)
    for name in ("metrics.csv", "eval.csv", "equations.txt"):
        assert (again / name).read_bytes() == (run / name).read_bytes(), name
    # the schedule changed the run: with a constant penalty it is another one
    constant = train(
        preset("smoke", "ks", **KS, **{**ramp, "l0_penalty_growth": 1.0}), tmp_path / "c"
    )
    assert (constant / "metrics.csv").read_bytes() != (run / "metrics.csv").read_bytes()
    with pytest.raises(ValueError, match="l0_penalty_growth: agent 'l1-poly-td3'"):
        preset("smoke", "ks", agent="l1-poly-td3", l0_penalty_growth=3.0)


def test_prune_refuses_what_it_cannot_prune(tmp_path, capsys, pruned):
    dense = train(preset("smoke", "ks", agent="td3", episodes=8), tmp_path / "td3")
    assert main(["prune", str(dense), "--terms", "3", "--out", str(tmp_path / "x")]) == 2
    assert "no sparse polynomial actor to prune" in capsys.readouterr().err
    with pytest.raises(ValueError, match="pruned already"):
        prune_run(pruned, tmp_path / "y", terms=2, episodes=8)
    unfinished = preset("smoke", "ks", **{**KS, "episodes": 24})
    train(unfinished, tmp_path / "part", stop_after_rounds=1)
    with pytest.raises(ValueError, match="not finished"):
        prune_run(tmp_path / "part", tmp_path / "z", terms=2, episodes=8)
    with pytest.raises(ValueError, match=r"prune\.terms: agent .td3."):
        preset("smoke", "ks", agent="td3", prune={"terms": 3, "at_episode": 8})
    with pytest.raises(ValueError, match=r"prune\.at_episode"):
        preset("smoke", "ks", prune={"terms": 3, "at_episode": 16})  # no round left
    with pytest.raises(ValueError, match=r"prune\.per"):
        preset("smoke", "ks", prune={"terms": 3, "at_episode": 8, "per": "sensor"})


def test_a_checkpoint_from_before_a_config_field_existed_still_resumes(tmp_path, pruned):
    config = preset("smoke", "ks", **PRUNED)
    train(config, tmp_path / "run", stop_after_rounds=3)
    path = tmp_path / "run" / "checkpoint.pt"
    state = load_checkpoint(path)
    del state["config"]["prune"]["selection"]  # as written before prune.selection existed
    save_checkpoint(path, state)
    train(config, tmp_path / "run", resume=True)
    assert (tmp_path / "run" / "eval.csv").read_bytes() == (pruned / "eval.csv").read_bytes()


@pytest.mark.parametrize("agent", ["l0-poly-ddpg", "l0-poly-sac", "l1-poly-ppo"])
def test_every_algorithm_prunes_through_the_same_seam(tmp_path, agent):
    config = preset("smoke", "ks", agent=agent, prune={"terms": 2, "at_episode": 8})
    run = train(config, tmp_path / agent)
    actor, per_actuator = law_terms(run)
    assert actor.is_pruned and max(per_actuator) <= 2
    assert float(actor.regularization_loss()) == 0.0
    report = json.loads((run / "pruning.json").read_text())
    assert report["active_after"] == sum(per_actuator)


def test_auto_selection_is_the_measured_choice_per_pde(pruned):
    assert preset("smoke", "ks").prune_selection == "contribution"
    assert preset("smoke", "cdr").prune_selection == "greedy"
    assert json.loads((pruned / "pruning.json").read_text())["selection"] == "contribution"
    with pytest.raises(ValueError, match=r"prune\.per must be 'actuator' with the greedy"):
        preset("smoke", "cdr", prune={"terms": 3, "at_episode": 8, "per": "total"})
