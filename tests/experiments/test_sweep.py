"""Sweeps on the local process backend and on a local Ray instance."""

import json

import pytest

from sparsepolicy.experiments.sweep import job_state, plan_jobs, run_sweep

OVERRIDES = {"episodes": 16, "checkpoint_every": 8}


def test_local_sweep_trains_then_skips_and_reports_failures(tmp_path):
    jobs = plan_jobs("cdr", ["l0-poly-td3", "td3"], [1, 2], "smoke", tmp_path, OVERRIDES)
    assert [j.name for j in jobs][:2] == ["cdr/l0-poly-td3/seed-1", "cdr/l0-poly-td3/seed-2"]
    results = run_sweep(jobs, "local", workers=2)
    assert [r.status for r in results] == ["trained"] * 4
    assert all(job_state(j) == "done" for j in jobs)
    # a rerun skips finished jobs; a run directory that holds another config fails alone
    config_path = tmp_path / "cdr" / "td3" / "seed-2" / "config.json"
    stored = json.loads(config_path.read_text())
    config_path.write_text(json.dumps({**stored, "degree": 2}))
    again = run_sweep(jobs, "local", workers=2)
    assert [r.status for r in again] == ["skipped", "skipped", "skipped", "failed"]
    assert "different config" in again[3].error


def test_interrupted_job_is_resumed(tmp_path):
    from sparsepolicy.experiments.train import train

    (job,) = plan_jobs("cdr", ["l1-poly-td3"], [3], "smoke", tmp_path, OVERRIDES)
    train(job.config, job.run_dir, stop_after_rounds=1)
    assert job_state(job) == "partial"
    (result,) = run_sweep([job], "local", workers=1)
    assert result.status == "resumed" and job_state(job) == "done"


def test_ray_backend_gives_the_local_results(tmp_path):
    pytest.importorskip("ray", reason="the Ray backend is an optional extra")
    local = plan_jobs("cdr", ["l0-poly-td3"], [1, 7], "smoke", tmp_path / "local", OVERRIDES)
    remote = plan_jobs("cdr", ["l0-poly-td3"], [1, 7], "smoke", tmp_path / "ray", OVERRIDES)
    assert [r.status for r in run_sweep(local, "local", workers=2)] == ["trained"] * 2
    assert [r.status for r in run_sweep(remote, "ray", workers=2)] == ["trained"] * 2
    for a, b in zip(local, remote, strict=True):
        for name in ("metrics.csv", "eval.csv"):
            assert (tmp_path / "local" / a.name / name).exists()
            left = (tmp_path / "local" / a.name / name).read_text()
            assert left == (tmp_path / "ray" / b.name / name).read_text()


def test_bad_sweep_arguments():
    with pytest.raises(ValueError, match="backend must be one of"):
        run_sweep([], "slurm")
    with pytest.raises(ValueError, match="at least one agent"):
        plan_jobs("ks", [], [1], "smoke", "out")
    with pytest.raises(ValueError, match="agent must be one of"):
        plan_jobs("ks", ["a2c"], [1], "smoke", "out")
