"""Bad input gets a clear error naming the field or file, before any work (exit code 2 on the
command line), and nothing is allocated or trained first."""

import math
import sys
import time

import numpy as np
import pytest
import torch

from sparsepolicy.cli import main
from sparsepolicy.experiments import preset, train
from sparsepolicy.experiments.config import TrainConfig, load_config
from sparsepolicy.experiments.runs import load_checkpoint, save_checkpoint


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"td3": {"actor_lr": "fast"}}, "td3.actor_lr must be a finite number"),
        ({"td3": {"critic_hidden": 256}}, "td3.critic_hidden must be a list of integers"),
        ({"td3": {"actor_hidden": [200000, 200000]}}, r"td3.actor_hidden must be .*8192"),
        ({"sac": {"target_entropy": "high"}}, "sac.target_entropy must be a finite number"),
        ({"ppo": {"epochs": 2.5}}, "ppo.epochs must be an integer"),
        ({"eval_episodes": 1.5}, "eval_episodes must be an integer"),
        ({"eval_episodes": "4"}, "eval_episodes must be an integer"),
        ({"l0_penalty": "abc"}, "l0_penalty must be a finite number"),
        ({"env": ["ks"]}, "env must be a string"),
        ({"eval_noise": math.inf}, "eval_noise must be a finite number"),
        ({"buffer_size": 10**10}, r"buffer_size must be in \[1, 100000000\]"),
        ({"num_envs": 10**7}, "num_envs must be in"),
        ({"degree": 40}, "degree must be in"),
        ({"time_limit": "forever"}, "time_limit must be"),
    ],
)
def test_config_values_of_the_wrong_type_or_range_name_the_field(data, message):
    with pytest.raises(ValueError, match=message):
        TrainConfig.from_dict(data)


def test_a_yaml_config_is_validated_the_same_way(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("td3:\n  actor_lr: fast\n")
    with pytest.raises(ValueError, match=r"td3\.actor_lr"):
        load_config(path)
    with pytest.raises(ValueError, match="does not exist"):
        load_config(tmp_path / "missing.yaml")


@pytest.mark.parametrize("content", ["[]", "{}", '{"env": "ks"}', "not json"])
def test_a_stored_run_config_must_be_complete(tmp_path, content, capsys):
    (tmp_path / "config.json").write_text(content)
    assert main(["evaluate", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "config.json" in err and ("mapping" in err or "lacks" in err or "JSON" in err)


def _bad_cli(argv, message, capsys, within=20.0):
    start = time.perf_counter()
    assert main(argv) == 2
    assert time.perf_counter() - start < within  # refused before any work
    err = capsys.readouterr().err
    assert message in err, err


def test_the_command_line_refuses_bad_paths_and_numbers_before_any_work(tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("x")
    train_argv = ["train", "--env", "cdr", "--preset", "smoke"]
    _bad_cli(
        [*train_argv, "--config", str(tmp_path / "missing.yaml"), "--out", "x"],
        "does not exist",
        capsys,
    )
    _bad_cli([*train_argv, "--out", str(afile)], "is a file", capsys)
    _bad_cli(
        [*train_argv, "--buffer-size", "10000000000", "--out", str(tmp_path / "r")],
        "buffer_size",
        capsys,
    )
    _bad_cli(["simulate", "--threads", "0"], "--threads must be an integer >= 1", capsys)
    _bad_cli(["evaluate", "run", "--threads", "0"], "--threads must be an integer >= 1", capsys)
    # a long simulation is never run just to fail at writing its result
    _bad_cli(
        ["simulate", "--env", "ks", "--num-envs", "64", "--out", str(afile)],
        "is a file",
        capsys,
        within=5.0,
    )
    _bad_cli(
        [
            "sweep",
            "--env",
            "cdr",
            "--preset",
            "smoke",
            "--agents",
            "td3",
            "--seeds",
            "1",
            "--episodes",
            "0",
            "--out",
            str(tmp_path / "s"),
        ],
        "episodes must be",
        capsys,
    )


def test_an_unwritable_output_is_a_clear_error(tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("x")
    # a directory cannot be made under a file (as on a read-only filesystem): exit 2, before
    # any work
    argv = ["train", "--env", "cdr", "--preset", "smoke", "--out", str(afile / "run")]
    _bad_cli(argv, f"{afile} is not a writable directory", capsys)


def test_resume_refuses_flags_it_would_ignore(tmp_path, capsys):
    run = train(preset("smoke", "cdr", episodes=8), tmp_path / "run")
    for flags, named in (
        (["--episodes", "128"], "--episodes"),
        (["--seed", "7"], "--seed"),
        (["--agent", "td3"], "--agent"),
        (["--td3-actor-lr", "1e-3"], "--td3-actor-lr"),
    ):
        _bad_cli(["train", "--resume", str(run), *flags], named, capsys)


def test_checkpoints_without_their_keys_or_with_an_impossible_round_are_refused(tmp_path):
    config = preset("smoke", "cdr", episodes=16, checkpoint_every=8)
    run = train(config, tmp_path / "run", stop_after_rounds=1)
    state = load_checkpoint(run / "checkpoint.pt")
    save_checkpoint(run / "checkpoint.pt", {**state, "round": 10**9})
    with pytest.raises(ValueError, match="round 1000000000 is not a round of this run"):
        train(config, run, resume=True)
    save_checkpoint(run / "checkpoint.pt", {"round": 1})
    with pytest.raises(ValueError, match="is not a training checkpoint"):
        train(config, run, resume=True)


def test_a_forged_actor_file_is_refused_by_bounds_before_anything_is_built(tmp_path):
    from sparsepolicy.policies import io as policy_io
    from sparsepolicy.policies import load_actor

    forged = {
        "mlp": {"obs_dim": 9, "act_dim": 8, "hidden_sizes": [200000, 200000]},
        "sparse_polynomial": {
            "obs_dim": 11,
            "act_dim": 8,
            "library": {"type": "polynomial", "n_inputs": 11, "degree": 40},
        },
    }
    for name, config in forged.items():
        path = tmp_path / f"{name}.safetensors"
        # anyone can recompute the checksum: it guards against corruption, not forgery
        policy_io._save(path, "actor", {"name": name, "config": config}, {"x": torch.zeros(1)})
        start = time.perf_counter()
        with pytest.raises(ValueError, match=r"8192|at most 100,000"):
            load_actor(path)
        assert time.perf_counter() - start < 2.0


def test_input_names_that_are_sympy_functions_stay_symbols():
    from sparsepolicy.policies import PolynomialLibrary, make_actor

    library = PolynomialLibrary(3, degree=2, input_names=["tanh", "exp", "sin"])
    torch.manual_seed(0)
    actor = make_actor(
        "sparse_polynomial", obs_dim=3, act_dim=2, library=library, sparsity="l0", init_bound=0.5
    ).eval()
    x = np.random.default_rng(0).uniform(-1, 1, (16, 3)).astype(np.float32)
    law = actor.equations(precision=12).to_callable()
    with torch.no_grad():
        np.testing.assert_allclose(law(x), actor(torch.as_tensor(x)).numpy(), atol=1e-6)


def test_complex_actions_are_refused():
    from sparsepolicy.envs import make_vec

    env = make_vec("sparsepolicy/ConvectionDiffusionReaction-v0", 2, autoreset_mode="Disabled")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action must be real"):
        env.step(np.full((2, 8), 0.5 + 0.5j))


def test_a_distilled_agent_without_its_extra_fails_before_training(tmp_path, monkeypatch):
    for module in ("pysindy", "pysindy.optimizers"):  # as if not installed: imports fail
        monkeypatch.setitem(sys.modules, module, None)
    config = preset("smoke", "cdr", agent="td3-distilled", episodes=8)
    with pytest.raises(ValueError, match=r"pip install sparsepolicy\[distill\]"):
        train(config, tmp_path / "run")
    assert not (tmp_path / "run" / "metrics.csv").exists()
