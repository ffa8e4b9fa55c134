"""Training runs end to end at smoke scale: determinism, resume, artefacts."""

import csv

import pytest
import torch

from sparsepolicy.experiments import preset, train
from sparsepolicy.experiments.runs import CsvLog, load_checkpoint
from sparsepolicy.policies import load_actor


def rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def smoke():
    return preset("smoke", "cdr", agent="l0-poly-td3", episodes=24, checkpoint_every=8)


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory, smoke):
    return train(smoke, tmp_path_factory.mktemp("a") / "run")


def test_run_directory_artefacts(uninterrupted):
    for name in (
        "config.json",
        "metrics.csv",
        "eval.csv",
        "checkpoint.pt",
        "actor.safetensors",
        "actor_selected.safetensors",
        "equations.txt",
        "equations_selected.txt",
    ):
        assert (uninterrupted / name).is_file(), name
    metrics = rows(uninterrupted / "metrics.csv")
    assert [int(r["episode"]) for r in metrics] == [8, 16, 24]
    assert int(metrics[-1]["updates"]) == 2 * 8 * 10  # two rounds after warm-up, 10 per episode
    evals = rows(uninterrupted / "eval.csv")
    assert {(r["set"], r["noise"]) for r in evals} == {
        ("validation", "0.0"),
        ("interpolation", "0.0"),
        ("interpolation", "0.25"),
        ("extrapolation", "0.0"),
        ("extrapolation", "0.25"),
    }
    assert load_checkpoint(uninterrupted / "checkpoint.pt")["round"] == 3
    assert "a1 = tanh(" in (uninterrupted / "equations.txt").read_text()
    assert any((uninterrupted / "tb").iterdir())  # TensorBoard events


def test_same_seed_gives_bit_identical_metrics(tmp_path, smoke, uninterrupted):
    again = train(smoke, tmp_path / "run")
    assert (again / "metrics.csv").read_text() == (uninterrupted / "metrics.csv").read_text()
    assert (again / "eval.csv").read_text() == (uninterrupted / "eval.csv").read_text()


def test_resume_after_interruption_equals_the_uninterrupted_run(tmp_path, smoke, uninterrupted):
    run_dir = tmp_path / "run"
    train(smoke, run_dir, stop_after_rounds=2)  # checkpoint at round 1 (episode 8) and 2
    # simulate a crash after round 2's metrics but before a later checkpoint: a half row
    with open(run_dir / "metrics.csv", "a") as f:
        f.write("24,3,-1.0,0.5")
    train(smoke, run_dir, resume=True)
    assert (run_dir / "metrics.csv").read_text() == (uninterrupted / "metrics.csv").read_text()
    assert (run_dir / "eval.csv").read_text() == (uninterrupted / "eval.csv").read_text()
    for name in ("actor.safetensors", "actor_selected.safetensors"):
        mine, theirs = load_actor(run_dir / name), load_actor(uninterrupted / name)
        assert mine.config() == theirs.config()
        for (key, a), (_, b) in zip(
            mine.state_dict().items(), theirs.state_dict().items(), strict=True
        ):
            assert torch.equal(a, b), (name, key)


def test_refuses_to_overwrite_or_resume_with_another_config(tmp_path, smoke, uninterrupted):
    # the way out in the command line's words, not the Python API's
    with pytest.raises(ValueError, match="already holds a run: continue it with --resume") as err:
        train(smoke, uninterrupted)
    assert "resume=True" not in str(err.value)
    other = preset("smoke", "cdr", agent="l1-poly-td3", episodes=24)
    with pytest.raises(ValueError, match="different config"):
        train(other, uninterrupted, resume=True)


def test_csv_log_drops_a_cut_row(tmp_path):
    log = CsvLog(tmp_path / "m.csv", ["episode", "x"])
    log.append([{"episode": 1, "x": 0.5}, {"episode": 2, "x": 0.25}])
    with open(tmp_path / "m.csv", "a") as f:
        f.write("3,0.1")
    assert [r["episode"] for r in log.read()] == ["1", "2"]
    log.truncate_after("episode", 1)
    assert [r["episode"] for r in log.read()] == ["1"]


def test_tuned_td3_fits_its_normalisation_after_warmup_and_resumes_exactly(tmp_path):
    import numpy as np

    from sparsepolicy.experiments.evaluate import evaluate_run

    config = preset("smoke", "cdr", agent="td3-tuned", episodes=24, checkpoint_every=8)
    assert config.algorithm_config.normalize and config.algorithm_config.max_grad_norm == 10.0
    full = train(config, tmp_path / "full")
    state = load_checkpoint(full / "checkpoint.pt")["agent"]
    assert state["normalization_fitted"] and state["reward_scale"] != 1.0
    actor = load_actor(full / "actor.safetensors")
    assert actor.net[0].std.min() < 0.99  # fitted statistics travel with the saved actor
    # the saved actor alone reproduces the run's own final evaluation
    final = [r for r in rows(full / "eval.csv") if int(r["episode"]) == 24]
    again = evaluate_run(full)
    np.testing.assert_allclose(
        [float(r["return"]) for r in final], [r["return"] for r in again], rtol=1e-6
    )
    part = tmp_path / "part"
    train(config, part, stop_after_rounds=1)  # stops inside the warm-up: not fitted yet
    assert not load_checkpoint(part / "checkpoint.pt")["agent"]["normalization_fitted"]
    train(config, part, resume=True)
    assert (part / "metrics.csv").read_text() == (full / "metrics.csv").read_text()


def test_normalising_agents_need_warmup():
    with pytest.raises(ValueError, match="warmup_episodes must be >= 1"):
        preset("smoke", "cdr", agent="td3-tuned", warmup_episodes=0)


def test_the_selected_actor_is_the_best_on_validation_and_reproduces_its_rows(tmp_path):
    from sparsepolicy.experiments.evaluate import evaluate_run, selected_episode

    config = preset("smoke", "cdr", agent="l0-poly-td3", episodes=32, eval_every=8)
    run = train(config, tmp_path / "run")
    evals = rows(run / "eval.csv")
    validation: dict[int, list[float]] = {}
    for r in evals:
        if r["set"] == "validation":
            assert r["noise"] == "0.0"  # selection reads the clean validation set only
            validation.setdefault(int(r["episode"]), []).append(float(r["return"]))
    assert sorted(validation) == [8, 16, 24, 32]
    means = {e: sum(v) / len(v) for e, v in validation.items()}
    best = max(means, key=means.get)
    assert selected_episode(evals, config) == best
    # the saved selected actor is the policy of that evaluation, on every set
    again = evaluate_run(run, which="selected")
    at_best = [r for r in evals if int(r["episode"]) == best]
    assert [(r["set"], r["noise"]) for r in again] == [
        (r["set"], float(r["noise"])) for r in at_best
    ]
    for mine, logged in zip(again, at_best, strict=True):
        assert mine["return"] == pytest.approx(float(logged["return"]), rel=1e-6)
    if best != 32:  # the final actor is another one
        final = evaluate_run(run)
        assert final[0]["return"] != again[0]["return"]


def test_validation_set_lies_in_the_training_box_off_the_grid_and_off_the_test_sets():
    import numpy as np

    from sparsepolicy.envs import pde_entry
    from sparsepolicy.experiments.evaluate import evaluation_sets

    for name in ("ks", "cdr"):
        space = pde_entry(name).pde.parameters
        sets = evaluation_sets(space, 8, 8)
        val = sets["validation"]
        assert val.shape == (8, space.dim)
        assert np.all((val >= space.train_low) & (val <= space.train_high))
        on_grid = np.all([np.isin(val[:, j], g) for j, g in enumerate(space.grid)], axis=0)
        assert not on_grid.any(), name
        for test in ("interpolation", "extrapolation"):
            distance = np.abs(val[:, None, :] - sets[test][None, :, :]).max(axis=-1)
            assert distance.min() > 0, (name, test)
