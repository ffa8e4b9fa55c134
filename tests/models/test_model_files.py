"""A saved model is a PDE by its file: ``--env runs/x/model.json`` trains inside it (and a
resumed run, or another process, finds it again by that name); ``sparsepolicy model`` prints
it with its errors and each refit's."""

import json

import pytest

import sparsepolicy
from sparsepolicy.cli import main
from sparsepolicy.envs import pde_entry
from sparsepolicy.envs import registry as registry_module
from task_envs import ring_task


@pytest.fixture(autouse=True)
def isolated_registry(monkeypatch):
    monkeypatch.setattr(registry_module, "_REGISTRY", dict(registry_module._REGISTRY))
    sparsepolicy.register_pde("task_envs:ring", ring_task())


@pytest.fixture
def saved(tmp_path, capsys):
    out = tmp_path / "ring-model"
    # 450 steps: 9 episodes of 50, 8 fit and 1 held out
    argv = ["identify", "--env", "task_envs:ring", "--steps", "450", "--degree", "2"]
    assert main([*argv, "--out", str(out)]) == 0
    capsys.readouterr()
    return out


def test_a_saved_model_trains_by_its_file_and_is_found_again_by_that_name(saved, tmp_path):
    from sparsepolicy.experiments.config import preset
    from sparsepolicy.experiments.evaluate import evaluate_run
    from sparsepolicy.experiments.runs import CsvLog
    from sparsepolicy.experiments.train import train

    file = saved / "model.json"
    entry = pde_entry(str(saved))  # the directory names its model.json
    assert entry.name == str(file.resolve()) and entry.pde.real_steps == 450
    config = preset("default", str(file), agent="l0-local-apg", episodes=36, eval_episodes=2)
    run = train(config, tmp_path / "run", stop_after_rounds=1)
    assert json.loads((run / "config.json").read_text())["env"] == str(file.resolve())
    # another process knows nothing of it: the name alone brings it back
    del registry_module._REGISTRY[str(file.resolve())]
    train(config, run, resume=True)
    rows = CsvLog(run / "metrics.csv", []).read()
    assert {int(r["real_steps"]) for r in rows} == {450}  # inside the model: what it cost
    scored = evaluate_run(run, which="selected", env="task_envs:ring")
    assert {r["set"] for r in scored} >= {"interpolation", "extrapolation"}


def test_model_prints_the_saved_model_with_its_errors_and_a_bad_file_is_named(
    saved, tmp_path, capsys
):
    assert main(["model", str(saved)]) == 0
    printed = capsys.readouterr().out
    assert printed.startswith("m0' - m0 = -0.4 m0")
    assert "held-out rollout error" in printed and "from 450 real control steps" in printed
    bad = tmp_path / "other.json"
    bad.write_text('{"env": "ks"}')
    with pytest.raises(SystemExit) as exit_:
        main(["train", "--env", str(bad), "--preset", "smoke"])
    assert exit_.value.code == 2 and "is not a saved model" in capsys.readouterr().err
    assert main(["model", str(tmp_path / "nowhere")]) == 2
    assert "no model.json there" in capsys.readouterr().err


def test_model_prints_each_refit_of_a_run(tmp_path, capsys):
    argv = ["train", "--env", "task_envs:ring", "--agent", "l0-local-model-apg"]
    argv += ["--model-real-steps", "450", "--model-degree", "2", "--model-refits", "1"]
    assert main([*argv, "--eval-episodes", "2", "--out", str(tmp_path / "run"), "--quiet"]) == 0
    capsys.readouterr()
    assert main(["model", str(tmp_path / "run")]) == 0
    printed = capsys.readouterr().out
    assert "\nrefit 1:\n" in printed and "from 1450 real control steps" in printed
