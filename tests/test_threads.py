"""One torch thread per command unless the user asks: ``--threads``, then ``OMP_NUM_THREADS``."""

import json

import pytest
import torch

from sparsepolicy._threads import resolve_threads, set_threads, thread_settings
from sparsepolicy.cli import main


def test_the_flag_wins_then_the_environment_then_one(monkeypatch):
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    assert resolve_threads(None) == 1
    monkeypatch.setenv("OMP_NUM_THREADS", "3")
    assert resolve_threads(None) == 3 and resolve_threads(2) == 2
    monkeypatch.setenv("OMP_NUM_THREADS", "many")
    with pytest.raises(ValueError, match="OMP_NUM_THREADS must be an integer >= 1; got 'many'"):
        resolve_threads(None)


def test_every_command_sets_its_threads_and_a_run_records_them(tmp_path, monkeypatch):
    monkeypatch.setenv("OMP_NUM_THREADS", "2")
    try:
        assert main(["modes", "--env", "cdr", "--mu", "0.005,0.2,0.2"]) == 0
        assert torch.get_num_threads() == 2
        assert main(["modes", "--env", "cdr", "--mu", "0.005,0.2,0.2", "--threads", "1"]) == 0
        assert torch.get_num_threads() == 1
        out = tmp_path / "run"
        argv = ["train", "--env", "cdr", "--preset", "smoke", "--episodes", "8", "--quiet"]
        assert main([*argv, "--out", str(out), "--threads", "2"]) == 0
        created = json.loads((out / "provenance.json").read_text())["created"]
        assert created["threads"] == {
            "torch_threads": 2,
            "blas_threads": 2,
            "OMP_NUM_THREADS": "2",
        }
        assert thread_settings()["torch_threads"] == 2
    finally:
        set_threads(1)  # the tests' own setting (conftest)


def test_numpy_s_blas_takes_the_same_count_as_torch():
    from threadpoolctl import threadpool_info

    def blas() -> set[int]:
        return {p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"}

    try:
        set_threads(2)
        assert blas() == {2}
        set_threads(1)  # a fit's least squares spins beside a busy process otherwise
        assert blas() == {1} and thread_settings()["blas_threads"] == 1
    finally:
        set_threads(1)
