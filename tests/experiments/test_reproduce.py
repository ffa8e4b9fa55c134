"""reproduce on the smoke preset: every artefact exists, every number comes from the runs."""

import csv
import json
import re
import shutil
import subprocess
import time

import matplotlib.image
import numpy as np
import pytest
import torch
from tests.experiments.test_report_html import assert_rendered, law_report

from sparsepolicy.cli import main
from sparsepolicy.envs import pde_entry
from sparsepolicy.experiments import figures
from sparsepolicy.experiments.baselines import selected_feedback
from sparsepolicy.experiments.confidence import improvement_interval, interval
from sparsepolicy.experiments.config import read_run_config
from sparsepolicy.experiments.evaluate import run_policy
from sparsepolicy.experiments.report import _html
from sparsepolicy.experiments.results import collect, summarize

#: The headline's columns: one row per agent.
HEADLINE = [
    "agent",
    "seeds",
    "c1 interp. clean",
    "c1 interp. noisy",
    "c1 extrap. clean",
    "c1 extrap. noisy",
    "active terms",
    "training time per run",
]
CELLS = [("interpolation", False), ("interpolation", True)]
CELLS += [("extrapolation", False), ("extrapolation", True)]


@pytest.fixture(scope="module")
def dnn_report(tmp_path_factory):
    """A reproduce of two DNN agents on two seeds (no law to prune or print: quick)."""
    out = tmp_path_factory.mktemp("report") / "cdr"
    argv = ["reproduce", "--env", "cdr", "--preset", "smoke", "--agents", "td3,td3-no-param"]
    assert main([*argv, "--seeds", "1,7", "--episodes", "8", "--out", str(out), "--quiet"]) == 0
    return out


def _table(part: str) -> tuple[list[str], list[list[str]]]:
    """The header and rows of the first Markdown table in ``part``."""
    lines = [line for line in part.splitlines() if line.startswith("|")]
    head, _, *rows = ([c.strip() for c in line.strip("|").split("|")] for line in lines)
    return head, rows


def test_the_headline_is_one_row_per_agent_the_zero_action_first(dnn_report):
    report = (dnn_report / "report.md").read_text()
    selected = report.split("### Selected policies (the headline)")[1].split("###")[0]
    final = report.split("### Final policies")[1].split("##")[0]
    assert _table(final)[0] == HEADLINE
    fixed = ["zero-action", "feedback"]  # the references no run trains, in every table
    assert [r[0] for r in _table(final)[1]] == [*fixed, "td3", "td3-no-param"]
    head, rows = _table(selected)
    assert head == HEADLINE
    assert [r[0] for r in rows] == [*fixed, "td3", "td3-no-param"]
    # each cell from the runs' files: results.csv (the selected policies and the reference)
    # and each run's timing.json
    results = list(csv.DictReader(open(dnn_report / "results.csv")))
    for row in rows:
        cells = dict(zip(HEADLINE, row, strict=True))
        mine = [r for r in results if r["agent"] == cells["agent"] and r["policy"] != "final"]
        for column, (set_name, noisy) in zip(HEADLINE[2:6], CELLS, strict=True):
            by_seed: dict[str, list[float]] = {}
            for r in mine:
                if r["set"] == set_name and (float(r["noise"]) > 0) == noisy:
                    by_seed.setdefault(r["seed"], []).append(float(r["c1"]))
            scores = np.array([by_seed[seed] for seed in sorted(by_seed)])  # seeds x entries
            mean, low, high = (float(v) for v in re.findall(r"-?\d+\.\d+", cells[column]))
            assert mean == pytest.approx(scores.mean(), abs=5e-4)
            assert (low, high) == pytest.approx(interval(scores), abs=5e-4)
            assert low <= mean <= high
        assert float(cells["active terms"]) == np.mean([int(r["active_terms"]) for r in mine])
        if cells["agent"] in fixed:
            assert cells["seeds"] == cells["training time per run"] == "-"
            continue
        runs = sorted((dnn_report / "runs" / "cdr" / cells["agent"]).iterdir())
        seconds = [json.loads((run / "timing.json").read_text())["train_seconds"] for run in runs]
        assert cells["seeds"] == "2"
        number, unit = cells["training time per run"].split()
        assert unit == "s" and float(number) == pytest.approx(np.mean(seconds), abs=0.5)


def test_the_report_says_which_cpus_trained_its_runs(dnn_report):
    from sparsepolicy._hardware import cpu_description

    report = (dnn_report / "report.md").read_text()
    assert f"Trained on: {cpu_description()} (4 runs)" in report
    provenance = report.split("## Provenance")[1]
    assert provenance.count(f"torch {torch.__version__}, {cpu_description()}") == 4


def test_the_verdicts_are_the_claims_probabilities_from_the_runs(dnn_report):
    report = (dnn_report / "report.md").read_text()
    section = report.split("### Verdicts (selected policies)")[1].split("###")[0]
    head, rows = _table(section)
    assert head == ["claim (X vs Y, seeds)", *(h.removeprefix("c1 ") for h in HEADLINE[2:6])]
    # td3 and td3-no-param ran: the one paper claim between them, on every set and noise
    assert [r[0] for r in rows] == [
        "observing the parameter helps the DNN (td3 vs td3-no-param, 2 / 2)"
    ]
    results = list(csv.DictReader(open(dnn_report / "results.csv")))
    verdicts = list(csv.DictReader(open(dnn_report / "verdicts.csv")))
    assert len(verdicts) == 4
    for column, (set_name, noisy) in zip(head[1:], CELLS, strict=True):
        matrices = []
        for agent in ("td3", "td3-no-param"):
            by_seed: dict[str, list[float]] = {}
            for r in results:
                if (r["agent"], r["policy"], r["set"]) == (agent, "selected", set_name) and (
                    float(r["noise"]) > 0
                ) == noisy:
                    by_seed.setdefault(r["seed"], []).append(float(r["c1"]))
            matrices.append(np.array([by_seed[seed] for seed in sorted(by_seed)]))
        p, low, high = improvement_interval(*matrices)
        cell = dict(zip(head, rows[0], strict=True))[column]
        assert [float(v) for v in re.findall(r"\d\.\d+", cell)] == pytest.approx(
            [p, low, high],
            abs=5.1e-3,  # printed to 2 digits: 0.875 is "0.88"
        )
        word = "yes" if low > 0.5 else "no" if high < 0.5 else "undecided"
        assert cell.endswith(f"**{word}**")
    assert (dnn_report / "figures" / "performance_profiles.png").stat().st_size > 0


@pytest.mark.slow
def test_the_html_report_shows_its_figures_in_a_real_browser(dnn_report, tmp_path):
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    if browser is None:
        pytest.skip("no chromium binary on PATH (Debian: apt-get install chromium)")
    page = (dnn_report / "report.html").read_text()
    # self-contained: every image inlined, nothing to fetch (no scripts, styles or frames)
    sources = re.findall(r"\b(?:src|href)\s*=\s*[\"']?([^\"'\s>]+)", page)
    figures_shown = (dnn_report / "report.md").read_text().count("\n![")  # one per figure
    assert len(sources) == figures_shown == 7
    assert all(v.startswith("data:image/png;base64,") for v in sources)
    assert not re.search(r"<(?:script|link|iframe|object|embed)\b|@import|url\(", page)
    shot = tmp_path / "report.png"
    command = [browser, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars"]
    command += [f"--screenshot={shot}", "--window-size=1200,2000"]
    subprocess.run([*command, (dnn_report / "report.html").as_uri()], check=True, timeout=120)
    pixels = matplotlib.image.imread(shot)[..., :3]  # (2000, 1200, 3) in [0, 1]
    assert pixels.shape[:2] == (2000, 1200)
    assert (pixels.min(axis=-1) < 0.9).mean() > 0.05  # not a blank page
    # the figures: saturated pixels (lines and colour maps, not black text on white) over a
    # figure's height, in many colours
    coloured = pixels.max(axis=-1) - pixels.min(axis=-1) > 0.2
    assert coloured.mean() > 0.01 and coloured.any(axis=1).sum() > 300
    assert len(np.unique((pixels[coloured] * 31).round(), axis=0)) > 50
    # the text the browser shows: Markdown rendered, no LaTeX; a DNN report has no law, so a
    # page with a law card shows the drawn law
    assert_rendered(_dom(browser, dnn_report / "report.html"), law=False)
    laws = tmp_path / "laws.html"
    laws.write_text(_html(law_report(tmp_path), tmp_path))
    assert_rendered(_dom(browser, laws))


def _dom(browser: str, page) -> str:
    """The DOM of a page as a headless Chromium builds it, offline."""
    command = [browser, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run"]
    command += ["--disable-background-networking", "--disable-component-update", "--disable-sync"]
    done = subprocess.run(
        [*command, "--dump-dom", page.as_uri()], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    return done.stdout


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
    start = time.perf_counter()
    assert main(argv) == 0
    seconds = time.perf_counter() - start
    # the time it states is the whole call's, its report included (seconds, rounded); the
    # HTML page is written after it, which takes seconds more on a loaded machine
    report = (out / "report.md").read_text()
    stated = re.search(r"wall time of this reproduce call: (\d+) s", report)
    assert int(stated.group(1)) >= seconds - max(1.5, 0.1 * seconds)
    artefacts = ("report.md", "report.html", "results.csv", "results.json", "summary.csv")
    for name in (*artefacts, "verdicts.csv"):
        assert (out / name).stat().st_size > 0, name
    figures = ("training_curves", "space_time", "uncontrolled", "sparsity", "generalisation")
    for fig in (*figures, "frontier", "performance_profiles"):
        for suffix in (".png", ".pdf", ".csv"):
            assert (out / "figures" / f"{fig}{suffix}").stat().st_size > 0, fig + suffix
    # every number of the report's two long tables (folded below the headline) is the summary
    # of the runs' own files (and of the zero-action reference), read back here from eval.csv
    summary = summarize(collect(out / "runs"))
    report = (out / "report.md").read_text()
    reference = [s for s in summary if s["agent"] == "zero-action"]
    assert len(reference) == 0  # collect() reads runs only; the reference is added by the report
    for policy in ("selected", "final"):
        part = report.split(f"<summary>{policy.capitalize()} policies</summary>")[1]
        part = part.split("</details>")[0]
        lines = [line for line in part.splitlines() if line.startswith("| ")][1:]
        fixed = ["zero-action"] * 4 + ["feedback"] * 4  # sets x noise each, in every table
        assert [c.split("|")[1].strip() for c in lines[:8]] == fixed
        agents = [s for s in summary if s["policy"] == policy]
        # the references + (2 agents and the pruned one) x sets x noise
        assert len(lines) == 8 + len(agents) == 8 + 3 * 2 * 2
        for line, s in zip(lines[8:], agents, strict=True):
            cells = [c.strip() for c in line.strip("|").split("|")]
            assert cells[:2] == [s["agent"], s["set"]]
            mean, std = (float(v) for v in re.findall(r"-?\d+\.\d+", cells[4]))
            expected = _mean_over_seeds(out / "runs", env, s, policy)
            assert mean == pytest.approx(expected[0], abs=0.051)
            assert std == pytest.approx(expected[1], abs=0.051)
    assert '<img src="data:image/png;base64,' in (out / "report.html").read_text()
    # the laws: the long one folded, whole (its lines broken between terms only), the short open
    laws = report.split("## Learned control laws")[1].split("### Law card")[0]
    for agent in ("l0-poly-td3", "l0-poly-td3+prune2"):
        text = laws.split(f"**{agent}** (seed-1):")[1].split("```")[1]
        block = text.strip("\n").splitlines()
        folded = "<details><summary>Show the 8 laws" in laws.split(f"**{agent}**")[1][:80]
        assert folded == (agent == "l0-poly-td3"), agent
        printed = (out / "runs" / env / agent / "seed-1" / "equations_selected.txt").read_text()
        assert _unwrap(block) == printed
        assert all(len(line) <= 96 or not re.search(r" [+-] ", line.strip()) for line in block)
    # results.csv holds exactly the collected evaluation rows, the zero-action reference and
    # the feedback baseline (one term per actuator)
    rows = list(csv.DictReader(open(out / "results.csv")))
    reference = [r for r in rows if r["agent"] == "zero-action"]
    assert len(reference) == 2 * 2 * 2  # sets x noise x parameters (smoke: 2 per set)
    baseline = [r for r in rows if r["agent"] == "feedback"]
    assert len(baseline) == len(reference)
    assert {int(r["active_terms"]) for r in baseline} == {pde_entry(env).pde.n_actuators}
    assert len(rows) == len(collect(out / "runs")) + len(reference) + len(baseline)
    zero = [float(r["c1"]) for r in reference]
    assert min(zero) > 0 and all(float(r["active_terms"]) == 0 for r in reference)
    # the pruned runs are their own agent, with at most 2 terms per actuator
    pruned = [r for r in rows if r["agent"] == "l0-poly-td3+prune2"]
    assert pruned and all(int(r["active_terms"]) <= 2 * 8 for r in pruned)
    # the L0 law is judged against the one-term baseline too: one law, no seeds to draw
    verdicts = list(csv.DictReader(open(out / "verdicts.csv")))
    against = [v for v in verdicts if v["y"] == "feedback"]
    assert len(against) == 4 and {(v["x"], v["runs_x"], v["runs_y"]) for v in against} == {
        ("l0-poly-td3", "2", "1")
    }
    assert "the L0 law beats proportional feedback" in report
    gain = selected_feedback(read_run_config(out / "runs" / env / "td3" / "seed-1"))[0]
    assert f"a = -tanh(K s), at the gain K = {gain:g} that the validation set selects" in report
    assert "### Law card: l0-poly-td3+prune2 (seed-1)" in report
    # the frontier: every budget of both seeds' unpruned law, and the fine-tuned pruned runs
    frontier = list(csv.DictReader(open(out / "frontier.csv")))
    cut = {(r["seed"], r["budget"]) for r in frontier if r["kind"] == "pruned, no retraining"}
    budgets = ["1", "2", "3", "5", "8", "10", "20", "all"]
    assert cut == {(seed, b) for seed in ("1", "7") for b in budgets}
    assert {r["agent"] for r in frontier if r["kind"] == "fine-tuned"} == {"l0-poly-td3+prune2"}
    assert "## Sparsity-performance frontier" in report


def _unwrap(block: list[str]) -> str:
    """A law as the report prints it, its continuation lines (indented, starting with the sign
    between two terms) joined back."""
    out = []
    for line in block:
        if re.match(r"    [+-] ", line):
            out[-1] += " " + line.strip()
        else:
            out.append(line)
    return "\n".join(out) + "\n"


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


def test_the_figures_episodes_are_the_runs_own(tmp_path):
    """A smoke run's episodes are short; its figures show those, not the PDE's whole episode."""
    entry, mu = pde_entry("cdr"), [0.005, 0.2, 0.3]
    zero = figures._zero_policy(entry.pde.n_actuators)
    for steps in (5, None):
        figures.space_time(None, entry, tmp_path / f"uncontrolled-{steps}", [mu], (), steps)
        shown = next(csv.DictReader(open(tmp_path / f"uncontrolled-{steps}.csv")))
        episode = run_policy(entry.env_id, zero, np.array([mu]), max_episode_steps=steps)
        assert float(shown["c1"]) == pytest.approx(float(episode["c1"][0]), rel=1e-12)
    short, whole = (
        next(csv.DictReader(open(tmp_path / f"uncontrolled-{s}.csv"))) for s in (5, None)
    )
    assert short["c1"] != whole["c1"]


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


def test_the_report_says_what_each_baseline_outside_the_paper_is():
    from sparsepolicy.experiments.report import agent_notes

    assert agent_notes({"td3", "l0-poly-td3"}) == []
    (tuned,) = agent_notes({"td3-tuned"})
    assert "normalisation" in tuned and "local" not in tuned
    # the local-critic DNN alone: what the tuned DNN is, and what its critic is
    (local,) = agent_notes({"td3-tuned-local", "l0-local-td3"})
    assert "normalisation" in local and "one 64-64 Q network shared by the actuators" in local


def test_a_shared_law_counts_its_own_terms_for_every_actuator_in_the_frontier():
    from sparsepolicy.experiments.results import summarize_frontier

    row = {"seed": 1, "kind": "pruned, no retraining", "budget": 3, "terms": 3}
    row |= {"set": "interpolation", "noise": 0.0, "index": 0, "c1": 0.5}
    # one law read by all 64 jets: 3 terms on each, not 3 / 64
    (shared,) = summarize_frontier([{**row, "agent": "l0-local-td3"}], n_actuators=64)
    (cut,) = summarize_frontier([{**row, "agent": "l0-local-td3+prune3"}], n_actuators=64)
    # a law per actuator: its terms in total, over the 8 actuators
    (own,) = summarize_frontier([{**row, "agent": "l0-poly-td3", "terms": 24}], n_actuators=8)
    assert shared["terms_per_actuator"] == cut["terms_per_actuator"] == 3.0
    assert own["terms_per_actuator"] == 3.0
