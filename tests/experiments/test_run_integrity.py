"""A run directory's logs always say what its checkpoint says happened, one process owns it,
and a stopped sweep takes its workers with it."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sparsepolicy.experiments import preset, train
from sparsepolicy.experiments.runs import CsvLog, RunDirectoryBusy, read_train_seconds, run_lock
from sparsepolicy.experiments.sweep import Job, plan_jobs, run_job

SMOKE = {"episodes": 32, "checkpoint_every": 0, "eval_every": 8}


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    return train(preset("smoke", "cdr", **SMOKE), tmp_path_factory.mktemp("ref") / "run")


def _killed_before_its_first_checkpoint(run_dir: Path) -> None:
    train(preset("smoke", "cdr", **SMOKE), run_dir, stop_after_rounds=3)
    assert not (run_dir / "checkpoint.pt").exists()
    assert len(CsvLog(run_dir / "metrics.csv", []).read()) == 3  # rows no checkpoint holds


@pytest.mark.parametrize("restart", ["resume", "fresh"])
def test_a_restart_without_checkpoint_starts_from_empty_logs(tmp_path, reference, restart):
    run_dir = tmp_path / "run"
    _killed_before_its_first_checkpoint(run_dir)
    config = preset("smoke", "cdr", **SMOKE)
    train(config, run_dir, resume=restart == "resume")
    for name in ("metrics.csv", "eval.csv"):
        assert (run_dir / name).read_bytes() == (reference / name).read_bytes(), name


def test_a_directory_holding_another_run_is_refused_unless_overwritten(tmp_path, reference):
    run_dir = tmp_path / "run"
    _killed_before_its_first_checkpoint(run_dir)
    other = preset("smoke", "cdr", **SMOKE, seed=7)
    with pytest.raises(ValueError, match="holds another run"):
        train(other, run_dir)
    assert len(CsvLog(run_dir / "metrics.csv", []).read()) == 3  # nothing was touched
    train(preset("smoke", "cdr", **SMOKE), run_dir, overwrite=True)
    assert (run_dir / "metrics.csv").read_bytes() == (reference / "metrics.csv").read_bytes()


def test_logs_have_one_line_ending_fresh_or_resumed(reference):
    for name in ("metrics.csv", "eval.csv"):
        assert b"\r" not in (reference / name).read_bytes(), name


def test_the_training_time_is_summed_over_the_calls_that_trained_a_run(tmp_path):
    config = preset("smoke", "cdr", episodes=24, checkpoint_every=8)  # a checkpoint per round
    run_dir = tmp_path / "run"
    start = time.perf_counter()
    train(config, run_dir, stop_after_rounds=1)
    first, first_call = read_train_seconds(run_dir), time.perf_counter() - start
    assert 0 < first <= first_call
    start = time.perf_counter()
    train(config, run_dir, resume=True)
    total, second_call = read_train_seconds(run_dir), time.perf_counter() - start
    assert first < total <= first + second_call
    # a run begun before the time was recorded stays unknown, not its last call's time
    train(config, run_dir, overwrite=True, stop_after_rounds=1)
    (run_dir / "timing.json").unlink()
    train(config, run_dir, resume=True)
    assert read_train_seconds(run_dir) is None


def test_one_process_owns_a_run_directory(tmp_path):
    run_dir = tmp_path / "run"
    config = preset("smoke", "cdr", episodes=8)
    with run_lock(run_dir):
        with pytest.raises(RunDirectoryBusy, match=f"pid {os.getpid()}"):
            train(config, run_dir)
        result = run_job(Job(config, str(run_dir)))
        assert result.status == "busy"
        assert not (run_dir / "metrics.csv").exists()
    train(config, run_dir)  # released


def test_the_lock_dies_with_its_process(tmp_path):
    code = (
        "import sys, time; from sparsepolicy.experiments.runs import run_lock\n"
        f"with run_lock({str(tmp_path)!r}):\n    print('locked', flush=True); time.sleep(60)\n"
    )
    holder = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert holder.stdout.readline().strip() == "locked"
    with pytest.raises(RunDirectoryBusy), run_lock(tmp_path):
        pass
    holder.kill()
    holder.wait()
    with run_lock(tmp_path):
        pass


def test_repeated_agents_or_seeds_make_one_job_each(tmp_path):
    jobs = plan_jobs("cdr", ["td3", "td3"], [1, 1, 7], "smoke", tmp_path)
    assert [j.name for j in jobs] == ["cdr/td3/seed-1", "cdr/td3/seed-7"]


def _descendants(pid: int) -> set[int]:
    out = subprocess.run(["ps", "-o", "pid=", "--ppid", str(pid)], capture_output=True, text=True)
    children = {int(p) for p in out.stdout.split()}
    return children.union(*(_descendants(c) for c in children))


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().split()[2]
    except FileNotFoundError:
        return False
    return state != "Z"


@pytest.mark.parametrize("backend", ["local", pytest.param("ray", marks=pytest.mark.slow)])
def test_sigterm_stops_the_sweep_and_its_workers_and_leaves_runs_resumable(tmp_path, backend):
    out = tmp_path / "sweep"
    argv = [sys.executable, "-m", "sparsepolicy.cli", "sweep", "--env", "cdr", "--preset"]
    argv += ["smoke", "--agents", "l0-poly-td3,td3", "--seeds", "1", "--episodes", "4000"]
    argv += ["--out", str(out), "--backend", backend, "--quiet"]
    sweep = subprocess.Popen(argv, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 180
    checkpoints = list(out.rglob("checkpoint.pt"))
    while len(checkpoints) < 2:  # both workers are training
        assert time.time() < deadline and sweep.poll() is None, "the sweep did not start"
        time.sleep(0.2)
        checkpoints = list(out.rglob("checkpoint.pt"))
    training = [w for w in _descendants(sweep.pid) if _alive(w)]
    assert len(training) >= 2
    sweep.send_signal(signal.SIGTERM)
    assert sweep.wait(timeout=120) == 128 + signal.SIGTERM
    assert "rerun the same command to resume" in sweep.stderr.read()
    deadline = time.time() + 60
    while any(_alive(w) for w in training):
        assert time.time() < deadline, "workers outlived the sweep"
        time.sleep(0.1)
    for job in plan_jobs("cdr", ["l0-poly-td3", "td3"], [1], "smoke", out, {"episodes": 4000}):
        with run_lock(Path(job.run_dir)):  # nobody holds it any more
            pass
        assert (Path(job.run_dir) / "checkpoint.pt").exists()


def test_provenance_is_recorded_and_a_resume_by_other_code_warns_or_refuses(tmp_path):
    import json

    from sparsepolicy import __version__
    from sparsepolicy.experiments import provenance

    run_dir = tmp_path / "run"
    config = preset("smoke", "cdr", episodes=16, checkpoint_every=8)
    train(config, run_dir, stop_after_rounds=1)
    data = json.loads((run_dir / "provenance.json").read_text())
    created = data["created"]
    assert created["sparsepolicy"] == __version__ and data["resumed"] == []
    assert created["torch"] and created["numpy"] and created["gymnasium"] and created["python"]
    assert created["git_commit"] is None or len(created["git_commit"]) == 40
    # the run was begun by another version: resuming says so, and refuses when strict
    created["sparsepolicy"] = "0.0.1"
    (run_dir / "provenance.json").write_text(json.dumps(data))
    with pytest.raises(provenance.ProvenanceMismatch, match=r"sparsepolicy 0.0.1 -> "):
        train(config, run_dir, resume=True, strict_provenance=True)
    with pytest.warns(UserWarning, match="begun by other code"):
        train(config, run_dir, resume=True)
    data = provenance.read(run_dir)
    assert data["created"]["sparsepolicy"] == "0.0.1" and len(data["resumed"]) == 1


def test_a_sweep_says_when_a_finished_run_was_trained_by_other_code(tmp_path):
    import json

    config = preset("smoke", "cdr", episodes=8)
    job = Job(config, str(tmp_path / "run"))
    assert run_job(job).status == "trained"
    again = run_job(job)
    assert again.status == "skipped" and again.error == ""
    data = json.loads((tmp_path / "run" / "provenance.json").read_text())
    data["created"]["torch"] = "1.0.0"
    (tmp_path / "run" / "provenance.json").write_text(json.dumps(data))
    noted = run_job(job)
    assert noted.status == "skipped" and "trained by other code (torch 1.0.0 -> " in noted.error


def test_resuming_auto_precision_on_a_cpu_that_resolves_it_otherwise_warns_or_refuses(tmp_path):
    import json
    import re

    from sparsepolicy.experiments import provenance

    def begun_on(cpu: str, **td3) -> tuple:
        run_dir = tmp_path / f"{cpu}-{len(td3)}"
        config = preset("smoke", "cdr", episodes=16, checkpoint_every=8, td3=td3)
        train(config, run_dir, stop_after_rounds=1)
        data = json.loads((run_dir / "provenance.json").read_text())
        data["created"]["cpu"] = cpu
        (run_dir / "provenance.json").write_text(json.dumps(data))
        return config, run_dir

    here = provenance.current()["cpu"]
    other = here.removesuffix("+AMX") if here.endswith("+AMX") else here + "+AMX"
    config, run_dir = begun_on(other, critic_precision="auto")
    with pytest.raises(provenance.ProvenanceMismatch, match=r"auto precision (bfloat16|float32)"):
        train(config, run_dir, resume=True, strict_provenance=True)
    with pytest.warns(UserWarning, match=rf"auto precision .*\({re.escape(other)}\) -> "):
        train(config, run_dir, resume=True)
    # fixed precisions compute the same everywhere: no warning
    config, run_dir = begun_on(other, critic_precision="float32", actor_precision="float32")
    train(config, run_dir, resume=True, strict_provenance=True)
