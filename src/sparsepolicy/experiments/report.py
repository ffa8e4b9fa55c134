"""``reproduce``: sweep, evaluation tables, figures and a report (Markdown and self-contained HTML).

Every number in the report is read from the runs' files (``results.csv`` is built from the
runs' ``eval.csv`` and ``metrics.csv``; the report's tables from ``results.csv`` and each run's
``timing.json``). The headline is one row per agent, the zero action first; the long table
(agent x set x noise) follows folded, and long laws are folded whole, broken between terms.
"""

from __future__ import annotations

import base64
import html
import json
import mimetypes
import platform
import re
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import torch
from markdown_it import MarkdownIt
from markdown_it.rules_inline import StateInline
from matplotlib.path import Path as MplPath
from matplotlib.textpath import TextPath
from matplotlib.transforms import Affine2D

from sparsepolicy import __version__
from sparsepolicy._atomic import atomic_write_text
from sparsepolicy.envs import PDEEntry, pde_entry
from sparsepolicy.experiments import confidence, figures, provenance
from sparsepolicy.experiments.config import (
    AGENTS,
    REPRODUCE_AGENTS,
    SEEDS,
    TrainConfig,
    read_run_config,
    run_label,
)
from sparsepolicy.experiments.evaluate import evaluate_run, load_run_policy
from sparsepolicy.experiments.laws import frontier_rows, law_equations, run_law_cards
from sparsepolicy.experiments.results import (
    BASELINE_AGENT,
    COLUMNS,
    FIXED_AGENTS,
    FRONTIER_COLUMNS,
    HEADLINE_CELLS,
    REFERENCE_AGENT,
    SUMMARY_COLUMNS,
    baseline_rows,
    collect,
    headline,
    reference_rows,
    run_directories,
    summarize,
    summarize_frontier,
    train_seconds,
    write_table,
)
from sparsepolicy.experiments.study import check_study
from sparsepolicy.experiments.sweep import JobResult, plan_jobs, plan_prune_jobs, run_sweep

__all__ = [
    "REPORT_STEPS",
    "TRANSFER_COLUMNS",
    "reproduce",
    "transfer_rows",
    "transfer_summary",
    "write_report",
]

#: Laws with more terms than this are folded (``<details>``) in the report.
FOLD_TERMS = 10

#: The steps of writing a report, in order (``write_report``'s ``on_step``).
REPORT_STEPS = ("results", "baselines", "figures", "transfer", "laws", "pages")

#: Where a printed law may break: before the sign that joins two terms.
_TERM_BREAK = re.compile(r" (?=[+-] )")


def reproduce(
    env: str,
    preset_name: str,
    out: str | Path,
    agents: Sequence[str] = REPRODUCE_AGENTS,
    seeds: Sequence[int] = SEEDS,
    backend: str = "local",
    workers: int = 2,
    address: str | None = None,
    overrides: dict | None = None,
    on_result: Callable[[JobResult], None] | None = None,
    prune_terms: int | None = None,
    transfer: Sequence[str] = (),
    overwrite: bool = False,
    on_report_step: Callable[[str], None] | None = None,
) -> Path:
    """Sweep every agent x seed, then write the tables, figures and report under ``out``.

    Args:
        prune_terms: Also prune every polynomial run to this many terms per actuator and
            fine-tune it (``sweep.plan_prune_jobs``), reported as ``<agent>+prune<K>``.
        transfer: PDEs of ``env``'s family on which every shared-law run (pruned ones
            included) is also evaluated zero-shot (:func:`transfer_rows`): ``transfer.csv``,
            a figure and a report section.
        overwrite: Replace another study in ``out`` (``study.check_study``).
        on_report_step: Called with each of :data:`REPORT_STEPS` as the report begins it
            (a progress display).

    Returns:
        The path of ``report.md``.

    Raises:
        study.StudyMismatch: ``out`` holds another study (and not ``overwrite``), before any
            run starts.
    """
    out = Path(out)
    start = time.perf_counter()
    jobs = plan_jobs(env, agents, seeds, preset_name, out / "runs", overrides)
    check_study(out, env, preset_name, jobs, overwrite)
    results = run_sweep(jobs, backend, workers, address, on_result)
    if prune_terms:
        done = {r.run_dir for r in results if r.status in ("trained", "resumed", "skipped")}
        sources = [j for j in jobs if j.run_dir in done]
        pruned = plan_prune_jobs(sources, prune_terms, out / "runs")
        results += run_sweep(pruned, backend, workers, address, on_result)
    failed = [r for r in results if r.status == "failed"]
    sweep_time = time.perf_counter() - start
    return write_report(
        out, env, preset_name, results, sweep_time, failed, transfer, on_report_step
    )


def _fmt(mean: float, std: float, digits: int) -> str:
    return f"{mean:.{digits}f} ± {std:.{digits}f}"


def _interval(value: float, low: float, high: float, digits: int) -> str:
    """``"0.052 [0.047, 0.058]"``: an estimate and its 95% interval."""
    return f"{value:.{digits}f} [{low:.{digits}f}, {high:.{digits}f}]"


def write_report(
    out: Path,
    env: str,
    preset_name: str,
    results: Sequence[JobResult],
    sweep_time: float,
    failed: Sequence[JobResult] = (),
    transfer: Sequence[str] = (),
    on_step: Callable[[str], None] | None = None,
) -> Path:
    """Tables, figures and ``report.md`` / ``report.html`` for the runs under ``out/runs``
    (with ``transfer``, the zero-shot table of :func:`transfer_rows` too).

    Args:
        sweep_time: Seconds the call spent before the report (its runs); the report states
            the whole call's time, its own included.
        on_step: Called with each of :data:`REPORT_STEPS` as it begins.
    """
    start = time.perf_counter()
    step = on_step or (lambda name: None)
    runs_dir, fig_dir = out / "runs", out / "figures"
    pde = pde_entry(env)
    step("results")
    rows = [r for r in collect(runs_dir) if r["env"] == env]
    first = _first_config(runs_dir, env)
    step("baselines")
    if first:
        rows += reference_rows(TrainConfig.from_dict(first))
        rows += baseline_rows(TrainConfig.from_dict(first))
    summary = summarize(rows)
    n_actuators = pde.pde.n_actuators
    frontier = frontier_rows(runs_dir, env) + [
        {"kind": "fine-tuned", "budget": r["agent"].split("+prune")[1], "terms": r["active_terms"]}
        | {k: r[k] for k in ("agent", "seed", "set", "noise", "index", "c1")}
        for r in rows
        if "+prune" in r["agent"] and r["policy"] == "selected"
    ]
    frontier_summary = summarize_frontier(frontier, n_actuators)
    write_table(out / "frontier.csv", frontier, FRONTIER_COLUMNS)
    write_table(out / "results.csv", rows, COLUMNS)
    write_table(out / "results.json", rows, COLUMNS)
    write_table(out / "summary.csv", summary, SUMMARY_COLUMNS)
    verdicts = confidence.verdicts(rows)
    write_table(out / "verdicts.csv", verdicts, confidence.VERDICT_COLUMNS)
    step("figures")
    pictures = _figures(runs_dir, pde, fig_dir, frontier_summary, rows)
    moved: list[dict] = []
    step("transfer")
    if transfer:
        zero_shot = transfer_rows(runs_dir, env, transfer)
        write_table(out / "transfer.csv", zero_shot, TRANSFER_COLUMNS)
        moved = transfer_summary(zero_shot)
        title = "Zero-shot transfer of the shared laws across domain sizes"
        pictures[title] = figures.transfer(moved, fig_dir / "transfer")
    lines = [f"# sparsepolicy: {env.upper()} reproduction ({preset_name} preset)", ""]
    lines += _headline_section(runs_dir, env, rows, summary, verdicts)
    if failed:
        lines += ["", "**Failed jobs** (not in the table):", ""]
        lines += [f"- {r.name}: {r.error.splitlines()[0]}" for r in failed]
    lines += ["", "## Figures", ""]
    for title, paths in pictures.items():
        png = paths[0].relative_to(out)
        lines += [
            f"### {title}",
            "",
            f"![{title}]({png}) ([PDF]({paths[1].relative_to(out)}),"
            f" [data]({png.with_suffix('.csv')}))",
            "",
        ]
    lines += _frontier_table(frontier_summary)
    lines += _transfer_table(moved)
    lines += [
        "## Every agent, test set and noise",
        "",
        "The rows of `summary.csv` (every evaluation row is in `results.csv`): return, c1, "
        "alpha c2 and active terms, mean ± std over seeds; c1's mean and interquartile mean "
        "(IQM) with their 95% bootstrap intervals over seeds.",
        "",
    ]
    for policy in ("selected", "final"):
        lines += _folded(f"{policy.capitalize()} policies", _summary_table(summary, policy))
    step("laws")
    lines += ["## Learned control laws (first seed, selected policy, physical parameters)", ""]
    lines += _equations(runs_dir, pde)
    lines += _law_cards(runs_dir, env)
    step("pages")
    lines += _provenance(runs_dir, results, (sweep_time, time.perf_counter() - start), first)
    report = out / "report.md"
    atomic_write_text(report, "\n".join(lines))
    atomic_write_text(out / "report.html", _html(lines, out))
    return report


def _figures(runs_dir: Path, pde, fig_dir: Path, frontier_summary, rows) -> dict[str, list[Path]]:
    """The report's figures, by title: each one's PNG, PDF and data files."""
    # the figures' episodes are the runs' own (the smoke preset's short ones, else the PDE's)
    horizons = {read_run_config(d).max_episode_steps for d in run_directories(runs_dir)}
    horizon = horizons.pop() if len(horizons) == 1 else None
    pictures = {
        "Training and evaluation curves": figures.training_curves(
            runs_dir, pde, fig_dir / "training_curves"
        )
    }
    if not pde.is_task:  # an external task has no state field to draw
        pictures["Control at the named test points, selected policies"] = figures.space_time(
            runs_dir, pde, fig_dir / "space_time", max_episode_steps=horizon
        )
        pictures["Uncontrolled solutions"] = figures.space_time(
            None,
            pde,
            fig_dir / "uncontrolled",
            agents=(),
            mus=_uncontrolled_mus(pde),
            max_episode_steps=horizon,
        )
    pictures |= {
        "Sparsity of the learned coefficients": figures.sparsity(
            runs_dir, pde, fig_dir / "sparsity"
        ),
        "Return across the parameter range": figures.generalisation(
            runs_dir, pde, fig_dir / "generalisation", max_episode_steps=horizon
        ),
        "c1 against the real control steps": figures.real_steps(
            runs_dir, pde, fig_dir / "real_steps"
        ),
        "Sparsity-performance frontier": figures.frontier(frontier_summary, fig_dir / "frontier"),
        "Performance profiles, selected policies": figures.performance_profiles(
            rows, fig_dir / "performance_profiles"
        ),
    }
    return {title: paths for title, paths in pictures.items() if paths}  # [] : nothing to draw


def _headline_section(runs_dir: Path, env: str, rows, summary, verdicts) -> list[str]:
    """What the numbers are, then the headline: one row per agent, selected and final, with
    the ``verdicts`` (``confidence.verdicts``) after the selected policies."""
    runs = run_directories(runs_dir)
    time_limits = sorted({read_run_config(d).learner_time_limit for d in runs})
    noises = sorted({r["noise"] for r in rows if r["noise"] > 0})
    gains = {r["gain"] for r in rows if r["agent"] == BASELINE_AGENT}
    gain = f"K = {gains.pop():g}" if gains else "K (none here: an actuator has no sensor)"
    seconds = train_seconds(runs_dir, env)
    cpus = provenance.cpus(runs)
    lines = [
        "c1 is the mean over seeds of each seed's mean over the test set's parameters "
        "(docs/contract.md), then [its 95% bootstrap interval over seeds]; deterministic "
        "policies; noisy: sensor noise of std "
        f"{', '.join(f'{n:g}' for n in noises) or 'n/a'}; `{REFERENCE_AGENT}` is the "
        f"uncontrolled PDE, the scale of every c1; `{BASELINE_AGENT}` is proportional feedback, "
        f"each actuator against its own sensor, a = -tanh(K s), at the gain {gain} that the "
        'validation set selects (docs/results.md, "The one-term baseline"). Active terms: the '
        "law's nonzero coefficients "
        "(a DNN's trainable parameters). Training time: the mean over seeds of each run's wall "
        "time, resumes included (a pruned run's is its fine-tuning alone). Time limit as the "
        f'learner treats it: {", ".join(time_limits) or "n/a"} (docs/results.md, "Time limits"). '
        f"Trained on: {cpus or 'no runs'} (the vector instructions, as torch names them; "
        "numpy and torch pick their kernels by them, and the same seed trained on another "
        "kind gives other numbers).",
        "",
        "### Selected policies (the headline)",
        "",
        "Each run's actor with the best clean return on the validation set (inside the training "
        "box, off the grid, disjoint from both test sets); the test sets play no part in the "
        "choice.",
        "",
        *_headline_table(headline(summary, seconds, "selected")),
        "",
        *_verdict_section(verdicts),
        "### Final policies",
        "",
        "Each run's actor at the end of training.",
        "",
        *_headline_table(headline(summary, seconds, "final")),
    ]
    for note in agent_notes({s["agent"] for s in summary}):
        lines += ["", note]
    return lines


def agent_notes(agents: set[str]) -> list[str]:
    """What the report says of the tuned DNN baselines among ``agents``, which are not in the
    paper (one paragraph for them all)."""
    tuned = sorted(a for a in agents if a in ("td3-tuned", "td3-tuned-local"))
    if not tuned:
        return []
    note = (
        f"{' and '.join(tuned)} {'are' if len(tuned) > 1 else 'is'} not in the paper: the DNN "
        "TD3 with observation and reward normalisation fitted on the warm-up data, "
        "gradient-norm clipping at 10 and a near-zero initial output layer "
        "(`sparsepolicy.experiments.AGENTS`)"
    )
    if "td3-tuned-local" in tuned:
        hidden = AGENTS["td3-tuned-local"].defaults["td3"]["critic_hidden"]
        note += (
            "; td3-tuned-local's critic is local: one "
            f"{'-'.join(map(str, hidden))} Q network shared by the actuators, each reading its "
            "nearest sensors, its own action and the means over the actuators "
            "(`--td3-critic local`)"
        )
    return [note + "."]


def _verdict_section(table) -> list[str]:
    """The paper's claims as probabilities of improvement with their verdicts (the rows of
    ``confidence.verdicts``, selected policies), one row per claim, a cell per test set and
    noise."""
    if not table:
        return []
    names = {"interpolation": "interp.", "extrapolation": "extrap."}
    cells = [(s, n > 0) for s, n in HEADLINE_CELLS]
    heads = [f"{names[s]} {'noisy' if noisy else 'clean'}" for s, noisy in cells]
    by_claim: dict[tuple, dict] = {}
    for r in table:
        key = (r["claim"], r["x"], r["y"], r["runs_x"], r["runs_y"])
        p = _interval(r["p"], r["low"], r["high"], 2)
        by_claim.setdefault(key, {})[(r["set"], r["noise"] > 0)] = f"{p} **{r['verdict']}**"
    lines = [
        "### Verdicts (selected policies)",
        "",
        'Each claim "X beats Y" as the probability that a run of X ends an episode with a '
        "lower c1 than a run of Y on the same entry of the set (ties half), averaged over the "
        "set's entries, with its 95% bootstrap interval over both agents' seeds (Agarwal et al. "
        "2021). The rule: **yes** when the interval lies above 0.5, **no** when it lies below, "
        '**undecided** otherwise (docs/results.md, "Intervals and verdicts").',
        "",
        "| claim (X vs Y, seeds) | " + " | ".join(heads) + " |",
        "|---|" + "---|" * len(cells),
    ]
    for (claim, x, y, runs_x, runs_y), values in by_claim.items():
        row = [values.get((s, noisy), "-") for s, noisy in cells]
        lines.append(f"| {claim} ({x} vs {y}, {runs_x} / {runs_y}) | " + " | ".join(row) + " |")
    return [*lines, ""]


def _provenance(runs_dir: Path, results, times: tuple[float, float], first) -> list[str]:
    """What produced the report: versions, machine, threads, the call's time (``times``: its
    runs', then its report's up to its pages), jobs and the code behind each run."""
    from sparsepolicy._memory import allocator_settings
    from sparsepolicy._threads import thread_settings

    runs, report = times
    threads = ", ".join(f"{k} {v}" for k, v in thread_settings().items())
    allocator = allocator_settings()["allocator"]
    return [
        "## Provenance",
        "",
        f"- sparsepolicy {__version__}, torch {torch.__version__}, numpy {np.__version__}, "
        f"Python {platform.python_version()}",
        f"- machine: {platform.platform()}, {platform.processor() or platform.machine()}",
        f"- wall time of this reproduce call: {runs + report:.0f} s (its runs {runs:.0f} s, "
        f"its report {report:.0f} s); threads of this process: {threads}; "
        f"allocator: {allocator}",
        "- jobs: " + ", ".join(f"{r.name} {r.status} ({r.wall_time:.0f} s)" for r in results),
        "- code that trained each run (its `provenance.json`): "
        + "; ".join(_trained_by(d) for d in run_directories(runs_dir)),
        f"- config of every run: `runs/<env>/<agent>/seed-<seed>/config.json`; first: "
        f"`{json.dumps(first)}`",
        "",
    ]


#: The columns of ``transfer.csv``: a result row (``results.COLUMNS``; ``env`` is the PDE
#: evaluated) with the PDE the run trained on.
TRANSFER_COLUMNS = ["trained_on", *COLUMNS]


def transfer_rows(runs_dir: Path, env: str, targets: Sequence[str]) -> list[dict]:
    """Every shared-law run of ``env`` under ``runs_dir`` (pruned ones included), its selected
    law evaluated zero-shot on each PDE of ``targets`` and on ``env`` itself with each PDE's
    own test sets (``evaluate_run(env=)``), and each PDE's zero action: rows of
    :data:`TRANSFER_COLUMNS` (``agent`` is the run's label, e.g. ``l0-local-td3+prune5``)."""
    names = list(dict.fromkeys([env, *(pde_entry(t).name for t in targets)]))
    rows, first = [], None
    for run in run_directories(runs_dir):
        config = read_run_config(run)
        if config.env != env or not AGENTS[config.agent].shared_law:
            continue
        first = first or config
        terms = int(load_run_policy(run, "selected")[1].active_terms().count)
        law = {"agent": run_label(config), "seed": config.seed, "policy": "selected"}
        for name in names:
            rows += [
                {**law, "episode": "", "active_terms": terms, **r}
                for r in evaluate_run(run, which="selected", env=name)
                if r["set"] != "validation"
            ]
    for name in names if first else ():
        zero = reference_rows(TrainConfig.from_dict({"env": name}, first))
        rows += [{"trained_on": "", **r} for r in zero]
    return [{k: r[k] for k in TRANSFER_COLUMNS} for r in rows]


def transfer_summary(rows: Sequence[dict]) -> list[dict]:
    """:func:`results.summarize` of :func:`transfer_rows` (mean and std over seeds per agent,
    evaluated PDE, set and noise), with each PDE's number of actuators."""
    return [{**r, "actuators": pde_entry(r["env"]).pde.n_actuators} for r in summarize(rows)]


def _transfer_table(summary: Sequence[dict]) -> list[str]:
    """The report's zero-shot table: per agent and PDE, clean c1 on both test sets."""
    if not summary:
        return []
    cell = {(r["agent"], r["env"], r["set"]): r for r in summary if r["noise"] == 0}
    # smallest domain first (the names do not sort by size: ks2d-16x16 < ks2d-8x8)
    envs = sorted({r["env"] for r in summary}, key=lambda e: pde_entry(e).pde.n_actuators)
    agents = list(dict.fromkeys(r["agent"] for r in summary))
    agents = [REFERENCE_AGENT] + [a for a in agents if a != REFERENCE_AGENT]
    lines = [
        "## Zero-shot transfer across domain sizes",
        "",
        "Each shared law's selected policy (trained on the first PDE) evaluated on every PDE "
        "with that PDE's own test sets; c1 clean, interpolation / extrapolation, mean ± std "
        "over seeds (`transfer.csv` has every row, clean and noisy).",
        "",
        "| agent | " + " | ".join(f"{e} ({pde_entry(e).pde.n_actuators})" for e in envs) + " |",
        "|---|" + "---|" * len(envs),
    ]
    for agent in agents:
        values = []
        for e in envs:
            a, b = cell[(agent, e, "interpolation")], cell[(agent, e, "extrapolation")]
            values.append(
                f"{_fmt(a['c1_mean'], a['c1_std'], 3)} / {_fmt(b['c1_mean'], b['c1_std'], 3)}"
            )
        lines.append(f"| {agent} | " + " | ".join(values) + " |")
    return [*lines, ""]


def _headline_table(rows: Sequence[dict]) -> list[str]:
    """The Markdown table of :func:`results.headline` rows: one per agent."""
    names = {"interpolation": "interp.", "extrapolation": "extrap."}
    cells = [f"c1 {names[s]} {'noisy' if noisy else 'clean'}" for s, noisy in HEADLINE_CELLS]
    lines = [
        "| agent | seeds | " + " | ".join(cells) + " | active terms | training time per run |",
        "|---|---:|" + "---:|" * len(cells) + "---:|---:|",
    ]
    for r in rows:
        reference = r["agent"] in FIXED_AGENTS
        c1 = [_interval(*r["c1"][cell], 3) if cell in r["c1"] else "-" for cell in HEADLINE_CELLS]
        seeds = "-" if reference else str(r["n_seeds"])
        wall = "-" if reference else _duration(r["train_seconds"])
        lines.append(
            f"| {r['agent']} | {seeds} | " + " | ".join(c1) + f" | {r['active_terms']:.0f} | "
            f"{wall} |"
        )
    return lines


def _duration(seconds: float | None) -> str:
    """``"0.4 s"``, ``"42 s"``, ``"3.5 min"``, ``"2.1 h"``; ``"n/a"`` if unknown."""
    if seconds is None:
        return "n/a"
    if seconds < 120:
        return f"{seconds:.1f} s" if seconds < 10 else f"{seconds:.0f} s"
    return f"{seconds / 60:.1f} min" if seconds < 7200 else f"{seconds / 3600:.1f} h"


def _folded(summary: str, lines: Sequence[str]) -> list[str]:
    """``lines`` (Markdown) inside ``<details>``, shown by clicking ``summary``."""
    return [
        f"<details><summary>{html.escape(summary)}</summary>",
        "",
        *lines,
        "",
        "</details>",
        "",
    ]


def _summary_table(summary: Sequence[dict], policy: str) -> list[str]:
    """The Markdown table of one policy's summary rows, the zero-action reference first."""
    lines = [
        "| agent | set | noise | seeds | return | c1 | c1 mean [95%] | c1 IQM [95%] | alpha c2 "
        "| active terms |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    rows = [s for agent in FIXED_AGENTS for s in summary if s["agent"] == agent]
    rows += [s for s in summary if s["policy"] == policy and s["agent"] not in FIXED_AGENTS]
    for s in rows:
        lines.append(
            f"| {s['agent']} | {s['set']} | {s['noise']:g} | {s['n_seeds']} | "
            f"{_fmt(s['return_mean'], s['return_std'], 1)} | "
            f"{_fmt(s['c1_mean'], s['c1_std'], 4)} | "
            f"{_interval(s['c1_mean'], s['c1_mean_low'], s['c1_mean_high'], 4)} | "
            f"{_interval(s['c1_iqm'], s['c1_iqm_low'], s['c1_iqm_high'], 4)} | "
            f"{_fmt(s['alpha_c2_mean'], s['alpha_c2_std'], 4)} | "
            f"{s['active_terms_mean']:.0f} |"
        )
    return lines


def _frontier_table(summary: Sequence[dict]) -> list[str]:
    """c1 of each law against its terms per actuator: pruned without retraining, and the
    fine-tuned pruned runs."""
    if not summary:
        return []
    lines = [
        "## Sparsity-performance frontier",
        "",
        "Each run's selected law cut to its largest terms per actuator (contribution on its "
        "own on-policy states) *without retraining*, and the pruned runs fine-tuned after "
        "pruning (`+prune<K>`, their selected law); mean ± std over seeds of c1.",
        "",
        "| agent | kind | budget | terms/actuator | interp. clean | interp. noisy | "
        "extrap. clean | extrap. noisy |",
        "|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    cells: dict[tuple, dict[tuple, str]] = {}
    terms: dict[tuple, float] = {}
    for s in summary:
        key = (s["agent"], s["kind"], str(s["budget"]))
        cells.setdefault(key, {})[(s["set"], s["noise"] > 0)] = _fmt(s["c1_mean"], s["c1_std"], 3)
        terms[key] = s["terms_per_actuator"]

    def order(key: tuple) -> tuple:
        budget = key[2]
        return key[0], key[1], int(budget) if budget.isdigit() else 10**9

    for key in sorted(cells, key=order):
        c = cells[key]
        values = [
            c.get((set_name, noisy), "-")
            for set_name in ("interpolation", "extrapolation")
            for noisy in (False, True)
        ]
        lines.append(
            f"| {key[0]} | {key[1]} | {key[2]} | {terms[key]:.1f} | " + " | ".join(values) + " |"
        )
    return [*lines, ""]


def _law_cards(runs_dir: Path, env: str, max_terms: int = 20) -> list[str]:
    """The law cards of the first seed of every agent whose selected law has at most
    ``max_terms`` terms per actuator (longer laws are only printed above)."""
    lines = []
    for run in _first_runs(runs_dir, env).values():
        _, actor, config = load_run_policy(run, "selected")
        if not hasattr(actor, "dictionary"):
            continue
        if int(actor.active_terms().mask.sum(dim=0).max()) > max_terms:
            continue
        label = f"{run.parent.name} ({run.name})"
        lines += [f"### Law card: {label}", ""]
        lines += [card.markdown() + "\n" for card in run_law_cards(run, "selected")]
    return lines


def _uncontrolled_mus(pde: PDEEntry) -> list[list[float]]:
    """The first, middle and last value of every parameter's training grid: the uncontrolled
    dynamics across the training box."""
    grid = pde.pde.parameters.grid
    return [[values[i * (len(values) - 1) // 2] for values in grid] for i in range(3)]


def _first_runs(runs_dir: Path, env: str) -> dict[str, Path]:
    """The first seed's run directory of every agent (and pruned variant) of ``env``."""
    by_agent: dict[str, list[Path]] = {}
    for run in run_directories(runs_dir):
        if read_run_config(run).env == env:
            by_agent.setdefault(run.parent.name, []).append(run)
    return {agent: sorted(dirs)[0] for agent, dirs in by_agent.items()}


def _equations(runs_dir: Path, pde: PDEEntry) -> list[str]:
    """The first seed's law of every agent whose policy is a sparse polynomial."""
    lines = []
    for agent, first in _first_runs(runs_dir, pde.name).items():
        _, actor, _ = load_run_policy(first, "selected")
        if not hasattr(actor, "equations"):
            continue
        lines += [f"**{agent}** ({first.name}):", ""]
        fit = first / "distillation.json"
        if fit.exists():
            report = json.loads(fit.read_text())
            lines += [
                f"Distilled from the trained DNN ({report['method']}, {report['n_samples']} "
                f"pairs): held-out action RMSE {report['holdout_action_rmse']:.4f}, "
                f"R^2 per actuator {', '.join(f'{r:.3f}' for r in report['holdout_r2'])}.",
                "",
            ]
        law = law_equations(actor, pde.pde)
        code = ["```", *(w for line in str(law).splitlines() for w in _wrap(line)), "```"]
        terms = max(len(one.terms) for one in law.simplified.laws)
        if terms <= FOLD_TERMS:
            lines += [*code, ""]
        else:
            laws = f"law ({terms} terms)" if len(law.laws) == 1 else f"{len(law.laws)} laws"
            each = "" if len(law.laws) == 1 else f" (up to {terms} terms each)"
            lines += _folded(f"Show the {laws}{each}", code)
    return lines


def _wrap(line: str, width: int = 96, indent: str = "    ") -> list[str]:
    """``line`` broken before the `` + `` / `` - `` between two terms, into pieces of at most
    ``width`` characters where the terms allow, the continuations indented: never inside a
    term, and ``" ".join`` of the stripped pieces gives ``line`` back."""
    pieces = _TERM_BREAK.split(line)
    out = [pieces[0]]
    for piece in pieces[1:]:
        if len(out[-1]) + 1 + len(piece) <= width:
            out[-1] += " " + piece
        else:
            out.append(indent + piece)
    return out


def _trained_by(run: Path) -> str:
    """``<agent>/<seed>: sparsepolicy V (commit C[, dirty]), torch T`` of one run."""
    data = provenance.read(run)
    name = f"{run.parent.name}/{run.name}"
    if data is None:
        return f"{name}: unknown (no provenance.json)"
    p = data["created"]
    commit = f"commit {p['git_commit'][:10]}" if p.get("git_commit") else "no git commit"
    dirty = ", dirty" if p.get("git_dirty") else ""
    resumed = f", resumed {len(data['resumed'])}x" if data["resumed"] else ""
    cpu = f", {p['cpu']}" if p.get("cpu") else ""
    return (
        f"{name}: sparsepolicy {p['sparsepolicy']} ({commit}{dirty}), torch {p['torch']}{cpu}"
        f"{resumed}"
    )


def _first_config(runs_dir: Path, env: str) -> dict:
    """The config of the first run of ``env`` below ``runs_dir`` (``{}`` if none)."""
    for run in run_directories(runs_dir):
        config = read_run_config(run)
        if config.env == env:
            return config.to_dict()
    return {}


#: The size, in CSS pixels, at which report.html draws a law (the page's text size).
MATH_SIZE = 16.0

#: The widest line of a law drawn in report.html, in CSS pixels: wider laws break between terms.
MATH_WIDTH = 960.0

#: ``\left(`` / ``\right)``: the law is drawn a line of terms at a time, and a line break would
#: split the pair (mathtext needs both in one expression); plain delimiters are as tall as one
#: line of terms needs.
_SIZED_DELIMITER = re.compile(r"\\(?:left|right)(?=[()\[\]|])")

#: An SVG path command per matplotlib path code.
_SVG_COMMANDS = {
    MplPath.MOVETO: "M",
    MplPath.LINETO: "L",
    MplPath.CURVE3: "Q",
    MplPath.CURVE4: "C",
    MplPath.CLOSEPOLY: "Z",
}

_STYLE = (
    "body{font-family:sans-serif;max-width:1100px;margin:auto}"
    "table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:2px 6px}"
    "pre{background:#f6f6f6;white-space:pre-wrap}summary{cursor:pointer;color:#1a5fb4}"
    "img,svg{max-width:100%;height:auto}.math{display:block;margin:.5em 0}"
)


def _html(lines: Sequence[str], root: Path) -> str:
    """The report's Markdown ``lines`` as one self-contained HTML page.

    CommonMark with tables (``markdown-it-py``), the report's own raw HTML (its folds) kept;
    every image under ``root`` inlined as a data URI and every link replaced by its target's
    name, so the page needs no other file; each ``$$...$$`` law drawn as SVG
    (:func:`_math_html`).
    """
    md = MarkdownIt("commonmark", {"html": True}).enable("table")
    md.inline.ruler.before("escape", "math", _math_rule)
    md.add_render_rule("math", lambda self, tokens, idx, *_: _math_html(tokens[idx].content))
    md.add_render_rule("image", _render_image)
    md.add_render_rule("link_open", lambda *_: "")
    md.add_render_rule("link_close", _render_link_close)
    body = md.render("\n".join(lines), {"root": root})
    head = f"<title>{html.escape(lines[0].lstrip('# ') if lines else '')}</title>"
    return f"<!doctype html><meta charset=utf-8>{head}<style>{_STYLE}</style>\n{body}"


def _math_rule(state: StateInline, silent: bool) -> bool:
    """markdown-it's inline rule for display math: ``$$...$$`` becomes one ``math`` token
    (before the other rules see it: ``_`` and ``\\`` in LaTeX are not Markdown)."""
    start = state.pos
    if not state.src.startswith("$$", start):
        return False
    end = state.src.find("$$", start + 2)
    if end < 0 or not state.src[start + 2 : end].strip():
        return False
    if not silent:
        state.push("math", "", 0).content = state.src[start + 2 : end]
    state.pos = end + 2
    return True


def _render_image(self, tokens, idx, options, env) -> str:
    """An image of the report's folder as a data URI: the page carries its figures."""
    token = tokens[idx]
    path = env["root"] / str(token.attrs["src"])
    mime = mimetypes.guess_type(path.name)[0] or "application/octet-stream"
    data = base64.b64encode(path.read_bytes()).decode()
    alt = html.escape(self.renderInlineAsText(token.children or [], options, env))
    return f'<img src="data:{mime};base64,{data}" alt="{alt}">'


def _render_link_close(self, tokens, idx, options, env) -> str:
    """A link's text followed by its target's name (``PDF: figures/x.pdf``) instead of a link:
    the page travels alone, its neighbour files may not."""
    opening = next(t for t in reversed(tokens[:idx]) if t.type == "link_open")
    return f": <code>{html.escape(str(opening.attrs['href']))}</code>"


def _math_html(latex: str) -> str:
    """A law as an inline SVG of its glyphs' outlines (:func:`_math_svg`), its plain text
    (:func:`_latex_text`) the drawing's title; the plain text in ``<code>`` where mathtext
    cannot draw it."""
    text = _latex_text(latex)
    try:
        drawing = _math_svg(latex, text)
    except Exception:  # the drawing is cosmetic: the text says the same, never fail the report
        drawing = f"<code>{html.escape(text)}</code>"
    return f'<span class="math">{drawing}</span>'


def _math_svg(latex: str, label: str) -> str:
    """``latex`` drawn by matplotlib's mathtext as one SVG path, broken into lines of at most
    :data:`MATH_WIDTH` pixels before the ``+`` / ``-`` between two terms.

    Glyphs are outlines, so the page needs no font, and one ``<path>`` per law needs no ids
    (several SVGs inline in one page would share matplotlib's glyph ids).

    Raises:
        ValueError: mathtext cannot parse a line, or the law draws nothing.
    """
    pad, x, y = 2.0, 0.0, 0.0
    placed = []
    first, *rest = _TERM_BREAK.split(_SIZED_DELIMITER.sub("", latex))
    # "{}" before a term's sign makes it binary (spaced as in the whole law), not unary
    for term in [first, *("{}" + term for term in rest)]:
        path = TextPath((0, 0), f"${term}$", size=MATH_SIZE)
        width = path.get_extents().x1
        if x > 0 and x + width > MATH_WIDTH - 2 * pad:  # the next line, indented
            x, y = 2 * MATH_SIZE, y + 1.7 * MATH_SIZE
        placed.append(path.transformed(Affine2D().scale(1, -1).translate(x, y)))
        x += width + 0.1 * MATH_SIZE
    law = MplPath.make_compound_path(*placed)
    if not len(law.vertices):
        raise ValueError(f"nothing to draw in {latex!r}")
    box = law.get_extents().padded(pad)
    label = html.escape(label)
    return (
        f'<svg width="{box.width:.1f}" height="{box.height:.1f}" '
        f'viewBox="{box.x0:.1f} {box.y0:.1f} {box.width:.1f} {box.height:.1f}" role="img" '
        f'aria-label="{label}"><title>{label}</title><path d="{_svg_path_data(law)}"/></svg>'
    )


def _svg_path_data(path: MplPath) -> str:
    """The ``d`` attribute of an SVG ``<path>`` drawing ``path``, to a tenth of a pixel."""
    return "".join(
        _SVG_COMMANDS[code]
        + ("" if code == MplPath.CLOSEPOLY else " ".join(f"{v:.1f}" for v in points))
        for points, code in path.iter_segments(simplify=False)
    )


def _latex_text(latex: str) -> str:
    r"""The plain text of a law's LaTeX, as ``Equations.__str__`` prints it:
    ``a_{1} = \tanh\left(-1.451 m_{6}^{2} \mu\right)`` reads ``a1 = tanh(-1.451 m6^2 mu)``
    (``\cdot 10^{-6}`` reads ``· 10^-6``)."""
    text = _SIZED_DELIMITER.sub("", latex).replace(r"\cdot", "·")
    text = re.sub(r"\\(?:text|mathrm|operatorname)\{([^{}]*)\}", r"\1", text)
    text = re.sub(r"\\[,;:! ]", " ", text)
    # a command's name, a space before its argument: \frac{m_{1}} reads "frac m1"
    text = re.sub(r"\\([A-Za-z]+)(?=([{A-Za-z0-9])?)", lambda m: m[1] + " " * bool(m[2]), text)
    braces = re.compile(r"([_^]?)\{([^{}]*)\}")
    while braces.search(text):  # innermost first: m_{6}^{2} reads m6^2
        text = braces.sub(_unbrace, text)
    text = re.sub(r"\s+", " ", re.sub(r"[{}\\]", "", text))
    return re.sub(r"\( | (?=\))", "", text).strip()


def _unbrace(group: re.Match) -> str:
    """One ``_{..}``, ``^{..}`` or ``{..}`` of LaTeX as text: a number or a sensor's index joins
    its name as the names are written (``m_{6}``: ``m6``, ``m_{L1}``: ``mL1``), a word keeps its
    ``_`` (``a_{i}``: ``a_i``), a power its ``^``."""
    mark, inner = group[1], group[2]
    if mark == "_" and re.fullmatch(r"[A-Z]*[0-9]*", inner):
        mark = ""
    return mark + inner
