"""Results of a sweep as tidy tables: one row per (run, policy, set, noise, parameter), and
summaries.

Every number comes from the runs' own files. Each run contributes two policies: ``final`` (the
evaluation rows of ``eval.csv`` at the last episode) and ``selected`` (the rows at the episode
whose clean validation return was best, the actor kept as ``actor_selected.safetensors``); the
active terms are those of ``metrics.csv`` at the same episode. :func:`collect` reads them,
:func:`reference_rows` adds the zero action (the uncontrolled PDE) as agent ``zero-action``,
:func:`summarize` gives mean and std over seeds per (env, agent, policy, set, noise), and
:func:`headline` folds a policy's summary into one row per agent (with each run's training time,
:func:`train_seconds`).
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sparsepolicy._atomic import atomic_write_text
from sparsepolicy.experiments import confidence
from sparsepolicy.experiments.config import TrainConfig, read_run_config, run_label
from sparsepolicy.experiments.evaluate import selected_episode, zero_action_rows
from sparsepolicy.experiments.runs import CsvLog, read_train_seconds

__all__ = [
    "COLUMNS",
    "FRONTIER_COLUMNS",
    "HEADLINE_CELLS",
    "REFERENCE_AGENT",
    "SUMMARY_COLUMNS",
    "collect",
    "headline",
    "reference_rows",
    "summarize",
    "summarize_frontier",
    "train_seconds",
    "write_table",
]

#: The agent name of the zero-action reference rows.
REFERENCE_AGENT = "zero-action"

COLUMNS = [
    "env",
    "agent",
    "seed",
    "policy",
    "episode",
    "set",
    "noise",
    "index",
    "mu",
    "return",
    "c1",
    "alpha_c2",
    "active_terms",
]
SUMMARY_COLUMNS = [
    "env",
    "agent",
    "policy",
    "set",
    "noise",
    "n_seeds",
    "return_mean",
    "return_std",
    "c1_mean",
    "c1_std",
    "c1_mean_low",
    "c1_mean_high",
    "c1_iqm",
    "c1_iqm_low",
    "c1_iqm_high",
    "alpha_c2_mean",
    "alpha_c2_std",
    "active_terms_mean",
]


def run_directories(sweep_dir: str | Path) -> list[Path]:
    """Every run directory below ``sweep_dir`` with an evaluated policy (``config.json``,
    ``eval.csv`` and ``actor_selected.safetensors``): a run that failed before its first
    evaluation is the sweep's failure to report, not a row."""
    return sorted(
        p.parent
        for p in Path(sweep_dir).rglob("config.json")
        if (p.parent / "eval.csv").exists() and (p.parent / "actor_selected.safetensors").exists()
    )


def collect(sweep_dir: str | Path) -> list[dict[str, Any]]:
    """The ``final`` and ``selected`` policies' test-set evaluations of every run below
    ``sweep_dir``, one row per episode (validation rows are for selection and stay out)."""
    rows = []
    for run in run_directories(sweep_dir):
        config = read_run_config(run)
        evals = CsvLog(run / "eval.csv", []).read()
        metrics = CsvLog(run / "metrics.csv", []).read()
        if not evals or not metrics:
            continue
        episodes = {
            "final": max(int(r["episode"]) for r in evals),
            "selected": selected_episode(evals, config),
        }
        active = {int(r["episode"]): int(r["active_terms"]) for r in metrics}
        for policy, episode in episodes.items():
            if episode is None:  # a run from before validation sets existed
                continue
            for r in evals:
                if int(r["episode"]) != episode or r["set"] == "validation":
                    continue
                rows.append(
                    {
                        "env": config.env,
                        "agent": run_label(config),
                        "seed": config.seed,
                        "policy": policy,
                        "episode": episode,
                        "set": r["set"],
                        "noise": float(r["noise"]),
                        "index": int(r["index"]),
                        "mu": r["mu"],
                        "return": float(r["return"]),
                        "c1": float(r["c1"]),
                        "alpha_c2": float(r["alpha_c2"]),
                        "active_terms": active[episode],
                    }
                )
    return rows


def reference_rows(config: TrainConfig) -> list[dict[str, Any]]:
    """The zero action on the test sets of ``config`` as result rows (agent ``zero-action``,
    policy ``none``, no seed, no active terms), so that every table gives c1 its scale."""
    return [
        {
            "env": config.env,
            "agent": REFERENCE_AGENT,
            "seed": "",
            "policy": "none",
            "episode": "",
            **{k: r[k] for k in ("set", "noise", "index", "mu", "return", "c1", "alpha_c2")},
            "active_terms": 0,
        }
        for r in zero_action_rows(config)
        if r["set"] != "validation"
    ]


def summarize(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Mean and std over seeds (of each seed's mean over parameters), and for c1 the mean and
    the interquartile mean with their 95% stratified-bootstrap intervals over seeds
    (:mod:`confidence`: a seed is a run, an entry of the set a task)."""
    c1 = confidence.score_matrices(rows)
    groups: dict[tuple, dict[int, list[dict[str, Any]]]] = {}
    for r in rows:
        key = (r["env"], r["agent"], r["policy"], r["set"], r["noise"])
        groups.setdefault(key, {}).setdefault(r["seed"], []).append(r)
    out = []
    for key, by_seed in sorted(groups.items()):
        env, agent, policy, set_name, noise = key
        per_seed = {
            k: np.array([np.mean([r[k] for r in v]) for v in by_seed.values()])
            for k in ("return", "c1", "alpha_c2", "active_terms")
        }
        scores = c1[key][1]
        mean_low, mean_high = confidence.interval(scores, confidence.aggregate_mean)
        iqm_low, iqm_high = confidence.interval(scores, confidence.aggregate_iqm)
        out.append(
            {
                "env": env,
                "agent": agent,
                "policy": policy,
                "set": set_name,
                "noise": noise,
                "n_seeds": len(by_seed),
                **{
                    f"{k}_{stat}": float(getattr(np, stat)(per_seed[k]))
                    for k in ("return", "c1", "alpha_c2")
                    for stat in ("mean", "std")
                },
                "c1_mean_low": mean_low,
                "c1_mean_high": mean_high,
                "c1_iqm": float(confidence.aggregate_iqm(scores)),
                "c1_iqm_low": iqm_low,
                "c1_iqm_high": iqm_high,
                "active_terms_mean": float(per_seed["active_terms"].mean()),
            }
        )
    return out


#: The c1 cells of a headline row, ``(test set, noisy)``, in the order a reader compares them.
HEADLINE_CELLS = (
    ("interpolation", False),
    ("interpolation", True),
    ("extrapolation", False),
    ("extrapolation", True),
)


def train_seconds(sweep_dir: str | Path, env: str) -> dict[str, list[float | None]]:
    """Per agent (``run_label``) of ``env``, the training wall time of each of its runs below
    ``sweep_dir`` in seconds (``None`` for a run trained before the time was recorded)."""
    out: dict[str, list[float | None]] = {}
    for run in run_directories(sweep_dir):
        config = read_run_config(run)
        if config.env == env:
            out.setdefault(run_label(config), []).append(read_train_seconds(run))
    return out


def headline(
    summary: Sequence[dict[str, Any]],
    seconds: dict[str, list[float | None]],
    policy: str = "selected",
) -> list[dict[str, Any]]:
    """One row per agent: the zero-action reference first, then ``policy``'s agents in
    ``summary`` order.

    Args:
        summary: Rows of :func:`summarize` (of one env).
        seconds: :func:`train_seconds`.
        policy: ``"selected"`` or ``"final"``.

    Returns:
        ``{agent, n_seeds, c1, active_terms, train_seconds}`` rows: ``c1[(set, noisy)]`` is
        the mean over seeds and its 95% bootstrap interval, ``(mean, low, high)`` (a cell of
        :data:`HEADLINE_CELLS`, absent if not evaluated),
        ``active_terms`` the mean over seeds, ``train_seconds`` the mean over the agent's runs
        (``None`` for the reference, or if a run's time is unknown).
    """
    rows: dict[str, dict[str, Any]] = {}
    for s in summary:
        if s["agent"] != REFERENCE_AGENT and s["policy"] != policy:
            continue
        times = seconds.get(s["agent"], [])
        row = rows.setdefault(
            s["agent"],
            {
                "agent": s["agent"],
                "n_seeds": s["n_seeds"],
                "c1": {},
                "active_terms": s["active_terms_mean"],
                "train_seconds": None if not times or None in times else float(np.mean(times)),
            },
        )
        row["c1"][(s["set"], s["noise"] > 0)] = (s["c1_mean"], s["c1_mean_low"], s["c1_mean_high"])
    reference = [rows.pop(REFERENCE_AGENT)] if REFERENCE_AGENT in rows else []
    return reference + list(rows.values())


#: Columns of ``frontier.csv`` (one row per run, budget and evaluation episode).
FRONTIER_COLUMNS = ["agent", "seed", "kind", "budget", "terms", "set", "noise", "index", "c1"]


def summarize_frontier(rows: Sequence[dict[str, Any]], n_actuators: int) -> list[dict[str, Any]]:
    """Per agent, kind, budget, test set and noise: the mean terms per actuator and c1 (mean
    and std over seeds of each seed's mean over parameters)."""
    groups: dict[tuple, dict[Any, list[dict[str, Any]]]] = {}
    for r in rows:
        key = (r["agent"], r["kind"], r["budget"], r["set"], r["noise"])
        groups.setdefault(key, {}).setdefault(r["seed"], []).append(r)
    out = []
    for (agent, kind, budget, set_name, noise), by_seed in groups.items():
        c1 = np.array([np.mean([r["c1"] for r in v]) for v in by_seed.values()])
        terms = np.mean([v[0]["terms"] for v in by_seed.values()])
        out.append(
            {
                "agent": agent,
                "kind": kind,
                "budget": budget,
                "set": set_name,
                "noise": noise,
                "n_seeds": len(by_seed),
                "terms_per_actuator": float(terms / n_actuators),
                "c1_mean": float(c1.mean()),
                "c1_std": float(c1.std()),
            }
        )
    return out


def write_table(path: str | Path, rows: Sequence[dict[str, Any]], columns: Sequence[str]) -> None:
    """Atomically write rows as CSV (``.csv``) or JSON (``.json``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".json":
        atomic_write_text(path, json.dumps(list(rows), indent=1) + "\n")
        return
    text = io.StringIO()
    writer = csv.DictWriter(text, list(columns), lineterminator="\n")
    writer.writeheader()
    writer.writerows({k: r[k] for k in columns} for r in rows)
    atomic_write_text(path, text.getvalue())
