"""compare: whether the runs below one directory beat those below another, every number from the
runs' own evaluations, and refusals that say what differs."""

import csv
import json
import shutil

import numpy as np
import pytest

from sparsepolicy.cli import main
from sparsepolicy.experiments import preset
from sparsepolicy.experiments.confidence import (
    aggregate_iqm,
    improvement_interval,
    interval,
    verdict,
)
from sparsepolicy.experiments.results import COMPARISON_COLUMNS, collect, compare
from sparsepolicy.experiments.train import train


def _runs(out, env="cdr", agent="td3", seeds=(1, 7), **overrides):
    for seed in seeds:
        config = preset("smoke", env, agent=agent, seed=seed, episodes=8, **overrides)
        train(config, out / f"seed-{seed}")
    return out


@pytest.fixture(scope="module")
def sides(tmp_path_factory):
    """Two seeds of the DNN TD3 with its actor step, two with a 3x smaller one (seconds each)."""
    root = tmp_path_factory.mktemp("compare")
    a = _runs(root / "a")
    b = _runs(root / "b", seeds=(1, 7, 92), td3={"actor_lr": 1e-4})
    return a, b


def _scores(rows, set_name, noise):
    by_seed = {}
    for r in rows:
        if r["policy"] == "selected" and r["set"] == set_name and r["noise"] == noise:
            by_seed.setdefault(r["seed"], {})[r["index"]] = r["c1"]
    return np.array([[v[i] for i in sorted(v)] for _, v in sorted(by_seed.items())])


def test_every_cell_is_recomputed_from_the_runs_evaluations(sides):
    a, b = sides
    result = compare(a, b)
    assert result.sides == (("cdr", "td3", [1, 7]), ("cdr", "td3", [1, 7, 92]))
    # the one field the sides differ in, each side's value as its config.json holds it
    assert result.differences == [("td3.actor_lr", "0.0003", "0.0001")]
    cells = {(r["set"], r["noise"]) for r in result.rows}
    assert cells == {(s, n) for s in ("interpolation", "extrapolation") for n in (0.0, 0.25)}
    rows_a, rows_b = collect(a), collect(b)
    for r in result.rows:
        x, y = _scores(rows_a, r["set"], r["noise"]), _scores(rows_b, r["set"], r["noise"])
        assert x.shape[0] == r["runs_a"] == 2 and y.shape[0] == r["runs_b"] == 3
        assert r["mean_a"] == pytest.approx(x.mean()) and r["mean_b"] == pytest.approx(y.mean())
        assert (r["mean_a_low"], r["mean_a_high"]) == pytest.approx(interval(x))
        assert (r["mean_b_low"], r["mean_b_high"]) == pytest.approx(interval(y))
        assert r["iqm_a"] == pytest.approx(aggregate_iqm(x))
        assert (r["p"], r["low"], r["high"]) == pytest.approx(improvement_interval(x, y))
        assert r["verdict"] == verdict(r["low"], r["high"])
    # and the other way round: P(B beats A) = 1 - P(A beats B)
    for r, back in zip(result.rows, compare(b, a).rows, strict=True):
        assert back["p"] == pytest.approx(1 - r["p"])


def test_the_command_prints_what_differs_and_writes_the_table(sides, tmp_path, capsys):
    a, b = sides
    table = tmp_path / "cmp.csv"
    assert main(["compare", str(a), str(b), "--csv", str(table)]) == 0
    out = capsys.readouterr().out
    assert f"A: {a}: td3 on cdr, 2 runs (seeds 1, 7)" in out
    assert f"B: {b}: td3 on cdr, 3 runs (seeds 1, 7, 92)" in out
    assert "td3.actor_lr: 0.0003 (A), 0.0001 (B)" in out
    written = list(csv.DictReader(open(table)))
    assert list(written[0]) == COMPARISON_COLUMNS
    for row, r in zip(written, compare(a, b).rows, strict=True):
        assert float(row["p"]) == pytest.approx(r["p"])
        line = next(x for x in out.splitlines() if x.startswith(f"{r['set']:<14}{r['noise']:>6g}"))
        assert line.endswith(r["verdict"]) and f"{r['p']:.2f} [" in line
    assert main(["compare", str(a), str(a)]) == 0
    assert "the runs' configs differ in nothing but their seeds" in capsys.readouterr().out


def test_comparisons_that_mean_nothing_are_refused_saying_why(sides, tmp_path, capsys):
    a, b = sides
    with pytest.raises(ValueError, match="holds no evaluated run"):
        compare(a, tmp_path)
    other_pde = _runs(tmp_path / "burgers", env="burgers", seeds=(1,))
    with pytest.raises(ValueError, match=r"runs on cdr, .* on burgers: compare one PDE"):
        compare(a, other_pde)
    mixed = tmp_path / "mixed"
    _runs(mixed / "td3", seeds=(1,))
    _runs(mixed / "blind", agent="td3-no-param", seeds=(1,))
    with pytest.raises(ValueError, match=r"2 kinds \(td3 on cdr, td3-no-param on cdr\)"):
        compare(mixed, a)
    fewer = _runs(tmp_path / "fewer", seeds=(1,), eval_episodes=1)
    # a run still training (here: stopped after its first round) would score a half-trained law
    config = preset("smoke", "cdr", agent="td3", seed=5, episodes=16, eval_every=8)
    train(config, tmp_path / "running" / "seed-5", stop_after_rounds=1)
    with pytest.raises(ValueError, match=r"seed-5 is not finished \(episode 8 of 16\)"):
        compare(tmp_path / "running", a)
    with pytest.raises(ValueError, match="not evaluated on the same entries"):
        compare(a, fewer)
    assert main(["compare", str(a), str(other_pde)]) == 2
    assert "compare one PDE" in capsys.readouterr().err


def test_a_side_can_be_proportional_feedback_on_the_other_sides_protocol(sides, capsys):
    from sparsepolicy.experiments.baselines import selected_feedback
    from sparsepolicy.experiments.config import read_run_config

    a, _ = sides
    config = read_run_config(a / "seed-1")
    gain, rows = selected_feedback(config)
    result = compare(a, "feedback")
    assert result.sides[1] == ("cdr", f"feedback (K = {gain:g}, chosen on the validation set)", [])
    for r in result.rows:
        law = [x["c1"] for x in rows if (x["set"], x["noise"]) == (r["set"], r["noise"])]
        assert r["runs_b"] == 1 and r["mean_b"] == pytest.approx(np.mean(law))
        x = _scores(collect(a), r["set"], r["noise"])
        assert (r["p"], r["low"], r["high"]) == pytest.approx(
            improvement_interval(x, np.array([law]))
        )
    assert main(["compare", str(a), "zero-action"]) == 0
    out = capsys.readouterr().out
    assert "B: zero-action: zero-action on cdr, one law, no seeds" in out
    assert "differ in nothing" not in out


def test_each_side_names_the_cpus_that_trained_it(sides, tmp_path, capsys):
    """The same seed trained with other CPU kernels gives other numbers, so a comparison says
    which trained each side: a side copied from another machine (its provenance says so) is
    named with its count of runs there."""
    from sparsepolicy._hardware import cpu_description

    a, b = sides
    here = cpu_description()
    assert compare(a, b).cpus == (f"{here} (2 runs)", f"{here} (3 runs)")
    mixed = tmp_path / "mixed"
    shutil.copytree(b, mixed)
    record = mixed / "seed-92" / "provenance.json"
    data = json.loads(record.read_text())
    data["created"]["cpu"] = "ZZ-elsewhere"
    record.write_text(json.dumps(data))
    (mixed / "seed-7" / "provenance.json").unlink()  # a run from before provenance existed
    result = compare(mixed, "feedback")
    assert result.cpus == (f"{here} (1 run), ZZ-elsewhere (1 run), unknown (1 run)", "")
    assert main(["compare", str(mixed), "feedback"]) == 0
    out = capsys.readouterr().out
    assert f"3 runs (seeds 1, 7, 92), trained on {result.cpus[0]}" in out
    assert "no seeds, trained" not in out  # a fixed law was trained nowhere
