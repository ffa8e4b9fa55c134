"""reproduce on the smoke preset: every artefact exists, every number comes from the runs."""

import csv
import json
import re

import pytest

from sparsepolicy.cli import main
from sparsepolicy.experiments.results import collect, summarize


@pytest.mark.parametrize("env", [pytest.param("cdr", marks=pytest.mark.slow), "ks"])
def test_reproduce_smoke_writes_every_artefact_from_the_runs(tmp_path, env):
    out = tmp_path / env
    argv = [
        "reproduce",
        "--env",
        env,
        "--preset",
        "smoke",
        "--agents",
        "l0-poly-td3,td3",
        "--seeds",
        "1,7",
        "--episodes",
        "16",
        "--prune",
        "2",
        "--out",
        str(out),
        "--quiet",
    ]
    assert main(argv) == 0
    for name in ("report.md", "report.html", "results.csv", "results.json", "summary.csv"):
        assert (out / name).stat().st_size > 0, name
    figures = ("training_curves", "space_time", "uncontrolled", "sparsity", "generalisation")
    for fig in (*figures, "frontier"):
        for suffix in (".png", ".pdf", ".csv"):
            assert (out / "figures" / f"{fig}{suffix}").stat().st_size > 0, fig + suffix
    # every number of the report's two tables is the summary of the runs' own files (and of
    # the zero-action reference), read back independently here from eval.csv
    summary = summarize(collect(out / "runs"))
    report = (out / "report.md").read_text()
    selected_part, final_part = report.split("### Final policies")
    final_part = final_part.split("\n## ")[0]  # up to the next section (frontier, laws)
    reference = [s for s in summary if s["agent"] == "zero-action"]
    assert len(reference) == 0  # collect() reads runs only; the reference is added by the report
    for policy, part in (("selected", selected_part), ("final", final_part)):
        lines = [line for line in part.splitlines() if line.startswith("| ")][1:]
        assert [c.split("|")[1].strip() for c in lines[:4]] == ["zero-action"] * 4
        agents = [s for s in summary if s["policy"] == policy]
        # reference + (2 agents and the pruned one) x sets x noise
        assert len(lines) == 4 + len(agents) == 4 + 3 * 2 * 2
        for line, s in zip(lines[4:], agents, strict=True):
            cells = [c.strip() for c in line.strip("|").split("|")]
            assert cells[:2] == [s["agent"], s["set"]]
            mean, std = (float(v) for v in re.findall(r"-?\d+\.\d+", cells[4]))
            expected = _mean_over_seeds(out / "runs", env, s, policy)
            assert mean == pytest.approx(expected[0], abs=0.051)
            assert std == pytest.approx(expected[1], abs=0.051)
    assert (
        "a1 = tanh(" in report
        and '<img src="data:image/png;base64,' in (out / "report.html").read_text()
    )
    # results.csv holds exactly the collected evaluation rows and the zero-action reference
    rows = list(csv.DictReader(open(out / "results.csv")))
    reference = [r for r in rows if r["agent"] == "zero-action"]
    assert len(reference) == 2 * 2 * 2  # sets x noise x parameters (smoke: 2 per set)
    assert len(rows) == len(collect(out / "runs")) + len(reference)
    zero = [float(r["c1"]) for r in reference]
    assert min(zero) > 0 and all(float(r["active_terms"]) == 0 for r in reference)
    # the pruned runs are their own agent, with at most 2 terms per actuator
    pruned = [r for r in rows if r["agent"] == "l0-poly-td3+prune2"]
    assert pruned and all(int(r["active_terms"]) <= 2 * 8 for r in pruned)
    assert "### Law card: l0-poly-td3+prune2 (seed-1)" in report
    # the frontier: every budget of both seeds' unpruned law, and the fine-tuned pruned runs
    frontier = list(csv.DictReader(open(out / "frontier.csv")))
    cut = {(r["seed"], r["budget"]) for r in frontier if r["kind"] == "pruned, no retraining"}
    budgets = ["1", "2", "3", "5", "8", "10", "20", "all"]
    assert cut == {(seed, b) for seed in ("1", "7") for b in budgets}
    assert {r["agent"] for r in frontier if r["kind"] == "fine-tuned"} == {"l0-poly-td3+prune2"}
    assert "## Sparsity-performance frontier" in report


def _mean_over_seeds(runs, env, summary_row, policy):
    """Mean and std over seeds of the return of one (agent, set, noise) of one policy, straight
    from each run's eval.csv: the final policy at the last episode, the selected one at the
    episode of the best clean validation return."""
    per_seed = []
    for run in sorted((runs / env / summary_row["agent"]).iterdir()):
        evals = list(csv.DictReader(open(run / "eval.csv")))
        pruned_at = json.loads((run / "config.json").read_text())["prune"]["at_episode"]
        validation = {}
        for r in evals:
            if r["set"] == "validation" and int(r["episode"]) > pruned_at:
                validation.setdefault(int(r["episode"]), []).append(float(r["return"]))
        last = max(int(r["episode"]) for r in evals)
        best = max(sorted(validation), key=lambda e: sum(validation[e]) / len(validation[e]))
        episode = last if policy == "final" else best
        values = [
            float(r["return"])
            for r in evals
            if int(r["episode"]) == episode
            and r["set"] == summary_row["set"]
            and float(r["noise"]) == summary_row["noise"]
        ]
        per_seed.append(sum(values) / len(values))
    mean = sum(per_seed) / len(per_seed)
    return mean, (sum((v - mean) ** 2 for v in per_seed) / len(per_seed)) ** 0.5


def test_figure_data_equals_the_evaluation_table(tmp_path):
    out = tmp_path / "cdr"
    main(
        [
            "reproduce",
            "--env",
            "cdr",
            "--preset",
            "smoke",
            "--agents",
            "td3",
            "--seeds",
            "1",
            "--episodes",
            "8",
            "--out",
            str(out),
            "--quiet",
        ]
    )
    curves = list(csv.DictReader(open(out / "figures" / "training_curves.csv")))
    evals = [
        r
        for r in csv.DictReader(open(out / "results.csv"))
        if r["agent"] == "td3" and r["policy"] == "final"
    ]
    clean = [float(r["return"]) for r in evals if float(r["noise"]) == 0.0]
    point = [r for r in curves if r["panel"] == "evaluation, clean" and r["metric"] == "return"]
    assert float(point[-1]["mean"]) == pytest.approx(sum(clean) / len(clean), rel=1e-9)


def test_a_run_that_failed_before_its_first_evaluation_is_reported_not_plotted(tmp_path):
    from sparsepolicy.experiments.report import write_report
    from sparsepolicy.experiments.sweep import JobResult

    out = tmp_path / "cdr"
    command = ["reproduce", "--env", "cdr", "--preset", "smoke", "--agents", "td3"]
    assert main([*command, "--seeds", "1", "--episodes", "8", "--out", str(out), "--quiet"]) == 0
    # what a run that diverged in its first round leaves: its config and empty logs
    crashed = out / "runs" / "cdr" / "l0-poly-td3" / "seed-1"
    crashed.mkdir(parents=True)
    config = json.loads((out / "runs" / "cdr" / "td3" / "seed-1" / "config.json").read_text())
    (crashed / "config.json").write_text(json.dumps({**config, "agent": "l0-poly-td3"}))
    for name in ("eval.csv", "metrics.csv"):
        header = (out / "runs" / "cdr" / "td3" / "seed-1" / name).read_text().splitlines()[0]
        (crashed / name).write_text(header + "\n")
    failure = JobResult(
        "cdr/l0-poly-td3/seed-1", str(crashed), "failed", 1.0, "ValueError: action must be finite"
    )
    report = write_report(out, "cdr", "smoke", [failure], 1.0, [failure]).read_text()
    assert "cdr/l0-poly-td3/seed-1: ValueError: action must be finite" in report
    assert "| l0-poly-td3 |" not in report and "| td3 |" in report
