"""A wrong PDE of one's own, a refused run, Ctrl-C and a full disk: each ends in a message that
says what is wrong and an exit code, never a traceback, and leaves nothing behind that blocks
the corrected retry (issue "kind failures", one test per numbered case)."""

import json
import os
import re
import signal
import subprocess
import sys
import textwrap
import time
import uuid

import pytest

from sparsepolicy.cli import main
from sparsepolicy.envs import PDECheckError, check_pde, definition_failures, pde_entry
from sparsepolicy.experiments import preset
from sparsepolicy.policies import make_actor, save_actor

# A user's module: the reaction-diffusion PDE of the tutorial, and wrong variants of it.
MODULE = textwrap.dedent(
    """
    import numpy as np
    import torch

    from sparsepolicy.envs import (
        ParameterSpace, ParametricPDE, PeriodicGrid, Timeline, gaussian_actuators,
    )


    class Good(ParametricPDE):
        def __init__(self):
            self.grid = PeriodicGrid(n_points=64, length=2 * np.pi)
            self.parameters = ParameterSpace(
                names=("nu", "r"), low=(0.05, 0.1), high=(0.4, 0.8),
                grid=((0.1, 0.2, 0.3), (0.2, 0.35, 0.5)), obs_scale=(0.1, 0.1),
                test_points={"interpolation": (0.25, 0.4), "extrapolation": (0.1, 0.75)},
            )
            self.timeline = Timeline(dt=0.05, warmup_steps=20, steps_per_action=4,
                                     n_control_steps=50)
            self.sensor_indices = 4 + 8 * np.arange(8)
            self.actuators = gaussian_actuators(self.grid, self.sensor_indices, sigma_cells=2.0)
            self.action_scale = 1.0
            self.blowup_bound = 1.0e4
            self._k2 = torch.as_tensor(self.grid.wavenumbers**2)[None, :]

        def linear_symbol(self, mu):
            return -mu[:, :1] * self._k2 + mu[:, 1:2]

        def initial_condition(self, rng):
            a, b = rng.normal(0.0, 0.5, size=2)
            return a * np.cos(self.grid.x) + b * np.sin(2 * self.grid.x)


    def raising():
        raise RuntimeError("the mesh file is missing")


    def not_a_pde():
        return 3


    class Empty(ParametricPDE):
        def __init__(self):
            pass

        def linear_symbol(self, mu):
            return mu

        def initial_condition(self, rng):
            return None


    class ShortInitialCondition(Good):
        def initial_condition(self, rng):
            return np.zeros(10)


    class ShortSymbol(Good):
        def linear_symbol(self, mu):
            return torch.zeros(mu.shape[0], 5, dtype=torch.float64)


    class NanInitialCondition(Good):
        def initial_condition(self, rng):
            return np.full(self.grid.n_points, np.nan)


    class Unstable(Good):
        def linear_symbol(self, mu):
            return torch.full((mu.shape[0], self.grid.n_modes), 50.0, dtype=torch.float64)
    """
)


@pytest.fixture
def user_module(tmp_path, monkeypatch):
    """The module's name, importable from ``tmp_path`` (a new name per test: the PDE
    registry and ``sys.modules`` are per process)."""
    name = f"userpde_{uuid.uuid4().hex[:8]}"
    (tmp_path / f"{name}.py").write_text(MODULE)
    monkeypatch.syspath_prepend(str(tmp_path))
    return name


def refused(capsys, argv) -> str:
    """stderr of a command that must be refused with exit 2 and no traceback."""
    try:
        code = main(argv)
    except SystemExit as exit_:  # argparse refuses a bad --env while parsing
        code = exit_.code
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err
    return err


# 1. A factory that raises
def test_a_factory_that_raises_is_named_with_its_error(tmp_path, capsys, user_module):
    out = tmp_path / "run"
    err = refused(capsys, ["train", "--env", f"{user_module}:raising", "--out", str(out)])
    assert f"{user_module}.raising() raised RuntimeError: the mesh file is missing" in err
    assert not out.exists()


# 2. A factory that returns something else
@pytest.mark.parametrize(
    ("factory", "reason"),
    [("not_a_pde", "returned int, not a ParametricPDE"), ("Empty", "Empty must set ['grid'")],
)
def test_a_factory_that_returns_no_pde_says_why(tmp_path, capsys, user_module, factory, reason):
    err = refused(capsys, ["train", "--env", f"{user_module}:{factory}", "--out", str(tmp_path)])
    assert reason in err
    assert "invalid _pde_name value" not in err


# 3. Arrays of the wrong length
def test_arrays_of_the_wrong_length_are_listed_by_check_pde_and_refused_by_train(
    tmp_path, capsys, user_module
):
    for factory, failure in (
        ("ShortInitialCondition", "initial_condition(rng) must have shape (64,); got (10,)"),
        ("ShortSymbol", "linear_symbol(mu) must have shape (4, 33) or (1, 33); got (4, 5)"),
    ):
        pde = pde_entry(f"{user_module}:{factory}").pde
        assert definition_failures(pde) == [failure]
        with pytest.raises(PDECheckError, match=rf"failed check_pde:\n- {re.escape(failure)}$"):
            check_pde(pde)
        out = tmp_path / factory
        err = refused(capsys, ["train", "--env", f"{user_module}:{factory}", "--out", str(out)])
        assert failure in err and not out.exists()


# 4. A NaN initial condition
def test_a_nan_initial_condition_is_refused_before_any_training(tmp_path, capsys, user_module):
    out = tmp_path / "run"
    env = f"{user_module}:NanInitialCondition"
    err = refused(capsys, ["train", "--env", env, "--preset", "smoke", "--out", str(out)])
    assert "initial_condition(rng) must be finite numbers; got 64 of 64 values NaN or inf" in err
    assert not out.exists()  # no run, no equations.txt
    err = refused(capsys, ["sweep", "--env", env, "--agents", "td3", "--out", str(out)])
    assert "NaN or inf" in err and not out.exists()


# 5. A PDE that blows up
def test_a_pde_that_blows_up_is_reported_as_the_pdes_blow_up(tmp_path, capsys, user_module):
    env = f"{user_module}:Unstable"
    err = refused(capsys, ["train", "--env", env, "--preset", "smoke", "--out", str(tmp_path)])
    assert "Unstable blows up before control starts: at mu=[" in err
    assert "blowup_bound = 10000 after the 20 uncontrolled warm-up steps" in err
    assert "action" not in err
    with pytest.raises(PDECheckError, match="blows up before control starts"):
        check_pde(pde_entry(env).pde)


# 6. A refused config blocks nothing
def test_a_refused_config_leaves_no_trace_and_the_corrected_retry_runs(tmp_path, capsys):
    out = tmp_path / "run"
    args = ["train", "--env", "cdr", "--agent", "l0-local-td3", "--preset", "smoke"]
    err = refused(capsys, [*args, "--local-window=100", "--out", str(out)])
    assert "window must be an integer in [1, n_sensors=8]; got 100" in err
    assert not out.exists()
    out.mkdir()  # an existing, empty --out stays empty
    refused(capsys, [*args, "--local-window=100", "--out", str(out)])
    assert list(out.iterdir()) == []
    assert (
        main([*args, "--local-window", "3", "--episodes", "8", "--out", str(out), "--quiet"]) == 0
    )
    assert json.loads((out / "config.json").read_text())["local_window"] == 3


# 7. Ctrl-C on train
def test_ctrl_c_on_train_says_how_to_resume_and_exits_130(tmp_path):
    out = tmp_path / "run"
    command = [sys.executable, "-m", "sparsepolicy.cli", "train", "--env", "cdr", "--quiet"]
    proc = subprocess.Popen(
        [*command, "--out", str(out)],
        stderr=subprocess.PIPE,
        text=True,
        cwd=tmp_path,
        # a terminal's Ctrl-C reaches the process: undo a SIG_IGN inherited from the test's
        # own launcher (a background job of a non-interactive shell ignores SIGINT)
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    deadline = time.time() + 120
    # metrics.csv appears before the first round: the interrupt lands in the run's first
    # seconds (TensorBoard's writer starting, numba loading its kernels), the hardest place
    while not (out / "metrics.csv").exists() and proc.poll() is None:
        assert time.time() < deadline, "the run did not start"
        time.sleep(0.05)
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    # generous: on a loaded 2-core CI machine a clean clone's first run is slow to unwind
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 130, err
    assert err.strip() == f"stopped by Ctrl-C; continue with: sparsepolicy train --resume {out}"


# 8. A full disk
def test_a_full_disk_is_one_message_without_a_thread_traceback(tmp_path):
    disk = tmp_path / "disk"
    disk.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=20k", "tmpfs", str(disk)])
    if mounted.returncode != 0:
        pytest.skip("cannot mount a 20 KiB tmpfs here (needs root)")
    try:
        result = subprocess.run(
            [
                sys.executable,
                "-m",
                "sparsepolicy.cli",
                "train",
                "--env",
                "ks",
                "--preset",
                "smoke",
                "--out",
                str(disk / "run"),
                "--quiet",
            ],
            capture_output=True,
            text=True,
            timeout=300,
        )
    finally:
        subprocess.run(["umount", str(disk)], check=True)
    assert result.returncode == 2
    assert result.stderr.splitlines() == ["error: [Errno 28] No space left on device"]


# 9. Bounds named one way, and a refused prune leaves no directory
@pytest.mark.parametrize("terms", ["0", "99999999"])
def test_prune_bounds_are_named_once_and_a_refused_prune_leaves_nothing(tmp_path, capsys, terms):
    source = tmp_path / "source"
    source.mkdir()
    config = preset("smoke", "cdr", agent="l0-poly-td3")
    (source / "config.json").write_text(json.dumps(config.to_dict()))
    out = tmp_path / "pruned"
    err = refused(capsys, ["prune", str(source), "--terms", terms, "--out", str(out)])
    assert f"prune.terms must be an integer in [1, 10000000]; got {terms}" in err
    assert not out.exists()


# 10. Actor files are deterministic
def test_an_actor_file_is_the_same_bytes_every_time_it_is_written(tmp_path):
    actor = make_actor("sparse_polynomial", obs_dim=3, act_dim=2, sparsity="l0")
    files = set()
    for i in range(8):
        save_actor(actor, tmp_path / f"actor{i}.safetensors")
        files.add((tmp_path / f"actor{i}.safetensors").read_bytes())
    assert len(files) == 1


def test_the_debug_flag_shows_the_traceback(tmp_path, user_module):
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "sparsepolicy.cli",
            "train",
            "--debug",
            "--env",
            f"{user_module}:NanInitialCondition",
            "--out",
            str(tmp_path / "run"),
        ],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), *sys.path])},
        cwd=tmp_path,
    )
    assert result.returncode == 1
    assert "Traceback" in result.stderr and "PDECheckError" in result.stderr
