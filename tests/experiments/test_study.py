"""One study per directory: ``reproduce`` refuses another study's directory before any work."""

import json
import time
from pathlib import Path

import pytest

from sparsepolicy.cli import main
from sparsepolicy.experiments.study import (
    STUDY_FILE,
    StudyMismatch,
    check_study,
    default_study_directory,
)
from sparsepolicy.experiments.sweep import plan_jobs


def _jobs(out: Path, preset: str, seeds=(1,), agents=("l0-poly-td3",), **overrides):
    return plan_jobs("ks", agents, seeds, preset, out / "runs", overrides)


def _write_runs(jobs) -> None:
    """The ``config.json`` of each job's run, as ``train`` leaves it (no training)."""
    for job in jobs:
        Path(job.run_dir).mkdir(parents=True)
        (Path(job.run_dir) / "config.json").write_text(json.dumps(job.config.to_dict()))


def test_the_default_directory_names_the_preset_and_is_a_valid_name():
    assert default_study_directory("ks", "smoke") == "runs/reproduce-ks-smoke"
    assert default_study_directory("mypde:MyPDE", "fast") == "runs/reproduce-mypde-MyPDE-fast"


def test_another_preset_is_refused_by_the_study_file_naming_the_way_out(tmp_path):
    check_study(tmp_path, "ks", "smoke", _jobs(tmp_path, "smoke"))
    assert json.loads((tmp_path / STUDY_FILE).read_text())["preset"] == "smoke"
    with pytest.raises(StudyMismatch, match=r"preset 'smoke' there, 'fast' asked.*--overwrite"):
        check_study(tmp_path, "ks", "fast", _jobs(tmp_path, "fast", agents=("l0-local-apg",)))


def test_runs_without_a_study_file_are_judged_by_their_evaluation_sizes(tmp_path):
    # a directory written before study.json existed: the smoke runs evaluate 2 entries a set
    _write_runs(_jobs(tmp_path, "smoke", seeds=(1, 7)))
    runs = r"2 runs \(runs/ks/l0-poly-td3/seed-1, ...\) have"
    with pytest.raises(StudyMismatch, match=runs + " eval_episodes 2, this study 4"):
        check_study(tmp_path, "ks", "fast", _jobs(tmp_path, "fast", agents=("l0-local-apg",)))


def test_a_run_of_the_same_agent_and_seed_with_another_config_names_the_fields(tmp_path):
    check_study(tmp_path, "ks", "smoke", _jobs(tmp_path, "smoke"))
    _write_runs(_jobs(tmp_path, "smoke"))
    with pytest.raises(StudyMismatch, match=r"seed-1: episodes 16 there, 24 asked"):
        check_study(tmp_path, "ks", "smoke", _jobs(tmp_path, "smoke", episodes=24))


def test_more_seeds_and_agents_join_the_same_study(tmp_path):
    check_study(tmp_path, "ks", "smoke", _jobs(tmp_path, "smoke"))
    _write_runs(_jobs(tmp_path, "smoke"))
    more = _jobs(tmp_path, "smoke", seeds=(1, 7, 92), agents=("l0-poly-td3", "td3"))
    check_study(tmp_path, "ks", "smoke", more)  # no error


def test_overwrite_removes_the_other_study(tmp_path):
    _write_runs(_jobs(tmp_path, "smoke"))
    (tmp_path / "report.md").write_text("old")
    (tmp_path / "transfer.csv").write_text("old")  # a study with --transfer; the next one not
    (tmp_path / "notes.txt").write_text("the user's own")
    check_study(tmp_path, "ks", "fast", _jobs(tmp_path, "fast", agents=("l0-local-apg",)), True)
    assert not (tmp_path / "runs").exists() and not (tmp_path / "report.md").exists()
    assert not (tmp_path / "transfer.csv").exists()
    assert (tmp_path / "notes.txt").exists()
    assert json.loads((tmp_path / STUDY_FILE).read_text())["preset"] == "fast"


def test_reproduce_refuses_another_study_in_under_five_seconds(tmp_path, capsys):
    out = tmp_path / "study"
    check_study(out, "ks", "smoke", _jobs(out, "smoke"))
    start = time.perf_counter()
    code = main(["reproduce", "--env", "ks", "--preset", "fast", "--out", str(out), "--quiet"])
    assert code == 2 and time.perf_counter() - start < 5
    error = capsys.readouterr().err
    assert "holds another study" in error and "--overwrite" in error
    assert not (out / "runs").exists()  # nothing trained


def test_an_agent_under_its_own_preset_joins_the_study_in_its_own_run_directory(tmp_path):
    from sparsepolicy.experiments.config import preset

    jobs = plan_jobs("ks2d-8x8", ["l0-local-td3", "l0-local-apg@fast"], [1], "default", tmp_path)
    fast = jobs[1]
    assert fast.run_dir == str(tmp_path / "ks2d-8x8" / "l0-local-apg" / "seed-1")
    assert fast.config == preset("fast", "ks2d-8x8", seed=1)
    assert jobs[0].config == preset("default", "ks2d-8x8", agent="l0-local-td3", seed=1)
    check_study(tmp_path / "study", "ks2d-8x8", "default", jobs)  # the same evaluation sets


def test_an_agent_named_under_two_presets_or_no_preset_is_refused():
    with pytest.raises(ValueError, match=r"\['l0-local-apg'\] named under two presets"):
        plan_jobs("ks", ["l0-local-apg", "l0-local-apg@fast"], [1], "default", "out")
    with pytest.raises(ValueError, match="'td3@' names no preset after '@'"):
        plan_jobs("ks", ["td3@"], [1], "default", "out")
    with pytest.raises(ValueError, match="the preset 'fast' of ks trains 'l0-local-apg'"):
        plan_jobs("ks", ["td3@fast"], [1], "default", "out")


def test_agents_whose_presets_evaluate_on_other_sets_are_refused_before_any_run(tmp_path):
    from dataclasses import replace

    jobs = _jobs(tmp_path, "smoke", agents=("l0-poly-td3", "td3"))
    jobs[1] = replace(jobs[1], config=replace(jobs[1].config, eval_episodes=8))
    with pytest.raises(StudyMismatch, match=r"evaluate on sets of other sizes.*td3: \{"):
        check_study(tmp_path, "ks", "smoke", jobs)
    assert not (tmp_path / STUDY_FILE).exists()
