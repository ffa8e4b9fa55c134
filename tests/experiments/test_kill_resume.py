"""A run killed with SIGKILL at an arbitrary point resumes to the uninterrupted result."""

import subprocess
import sys
import time

import pytest

from sparsepolicy.experiments import preset, train
from sparsepolicy.experiments.runs import load_checkpoint

EPISODES, EVERY = 64, 8  # 8 rounds, a checkpoint after each
ARGS = ["--env", "cdr", "--preset", "smoke", "--episodes", f"{EPISODES}"]
ARGS += ["--checkpoint-every", f"{EVERY}"]


def cli(*args):
    return [sys.executable, "-m", "sparsepolicy.cli", "train", *args, "--quiet"]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The uninterrupted run both kills are compared with."""
    config = preset("smoke", "cdr", episodes=EPISODES, checkpoint_every=EVERY)
    return train(config, tmp_path_factory.mktemp("reference") / "run")


@pytest.mark.parametrize("delay", [0.0, 0.4])
def test_sigkill_then_resume_equals_uninterrupted(tmp_path, reference, delay):
    out = tmp_path / "run"
    proc = subprocess.Popen(cli(*ARGS, "--out", str(out)))
    deadline = time.time() + 120
    while not (out / "checkpoint.pt").exists() and proc.poll() is None:
        assert time.time() < deadline, "no checkpoint appeared"
        time.sleep(0.01)
    time.sleep(delay)  # kill right after the first checkpoint, or somewhere later
    proc.kill()
    proc.wait()
    # the kill landed mid-run: a checkpoint exists, and it is not the last one
    assert proc.returncode == -9
    rounds = EPISODES // EVERY
    assert load_checkpoint(out / "checkpoint.pt")["round"] < rounds
    subprocess.run(cli("--resume", str(out)), check=True)
    assert (out / "metrics.csv").read_text() == (reference / "metrics.csv").read_text()
    assert (out / "eval.csv").read_text() == (reference / "eval.csv").read_text()
    for name in ("actor.safetensors", "actor_selected.safetensors", "equations.txt"):
        assert (out / name).read_bytes() == (reference / name).read_bytes(), name
    assert load_checkpoint(out / "checkpoint.pt")["round"] == rounds


def test_a_torn_checkpoint_gives_a_clear_error(tmp_path):
    path = tmp_path / "checkpoint.pt"
    train(preset("smoke", "cdr", episodes=8), tmp_path / "run")
    data = (tmp_path / "run" / "checkpoint.pt").read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="cannot load checkpoint"):
        load_checkpoint(path)
