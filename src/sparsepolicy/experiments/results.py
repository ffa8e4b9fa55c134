"""Results of a sweep as tidy tables: one row per (run, policy, set, noise, parameter), and
summaries.

Every number comes from the runs' own files. Each run contributes two policies: ``final`` (the
evaluation rows of ``eval.csv`` at the last episode) and ``selected`` (the rows at the episode
whose clean validation return was best, the actor kept as ``actor_selected.safetensors``); the
active terms are those of ``metrics.csv`` at the same episode. :func:`collect` reads them,
:func:`reference_rows` adds the zero action (the uncontrolled PDE) as agent ``zero-action`` and
:func:`baseline_rows` proportional feedback as agent ``feedback`` (:mod:`baselines`),
:func:`summarize` gives mean and std over seeds per (env, agent, policy, set, noise), and
:func:`headline` folds a policy's summary into one row per agent (with each run's training time,
:func:`train_seconds`), and :func:`compare` asks whether the runs of one directory beat those of
another, with intervals (how a default is re-checked against its alternative).
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sparsepolicy._atomic import atomic_write_text
from sparsepolicy.experiments import confidence, provenance
from sparsepolicy.experiments.baselines import selected_feedback
from sparsepolicy.experiments.config import AGENTS, TrainConfig, read_run_config, run_label
from sparsepolicy.experiments.evaluate import selected_episode, zero_action_rows
from sparsepolicy.experiments.runs import CsvLog, read_train_seconds

__all__ = [
    "BASELINE_AGENT",
    "COLUMNS",
    "COMPARISON_COLUMNS",
    "FIXED_AGENTS",
    "FRONTIER_COLUMNS",
    "HEADLINE_CELLS",
    "REFERENCE_AGENT",
    "SUMMARY_COLUMNS",
    "Comparison",
    "baseline_rows",
    "collect",
    "compare",
    "comparison_table",
    "config_differences",
    "headline",
    "reference_rows",
    "summarize",
    "summarize_frontier",
    "train_seconds",
    "write_table",
]

#: The agent name of the zero-action reference rows.
REFERENCE_AGENT = "zero-action"
#: The agent name of the proportional-feedback rows (:func:`baseline_rows`).
BASELINE_AGENT = "feedback"
#: The agents of every table that no run trains: no seeds, no training time.
FIXED_AGENTS = (REFERENCE_AGENT, BASELINE_AGENT)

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
    return _fixed_rows(config, REFERENCE_AGENT, "none", zero_action_rows(config), 0)


def baseline_rows(config: TrainConfig) -> list[dict[str, Any]]:
    """Proportional feedback at the gain the validation set selects
    (:func:`baselines.selected_feedback`) on the test sets of ``config``, as the rows of a
    ``selected`` policy of agent ``feedback`` with no seed (one law: nothing to draw), one term
    per actuator, each row also holding the ``gain``; none where the PDE's layout gives an
    actuator no sensor."""
    found = selected_feedback(config)
    if found is None:
        return []
    n_actuators = config.pde_entry.pde.n_actuators
    rows = _fixed_rows(config, BASELINE_AGENT, "selected", found[1], n_actuators)
    return [{**r, "gain": found[0]} for r in rows]


def _fixed_rows(config, agent: str, policy: str, rows, terms: int) -> list[dict[str, Any]]:
    return [
        {
            "env": config.env,
            "agent": agent,
            "seed": "",
            "policy": policy,
            "episode": "",
            **{k: r[k] for k in ("set", "noise", "index", "mu", "return", "c1", "alpha_c2")},
            "active_terms": terms,
        }
        for r in rows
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
    """One row per agent: the zero-action reference and the feedback baseline first (in every
    policy's table: neither has a final and a selected law), then ``policy``'s agents in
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
        (``None`` for the fixed agents, or if a run's time is unknown).
    """
    rows: dict[str, dict[str, Any]] = {}
    for s in summary:
        if s["agent"] not in FIXED_AGENTS and s["policy"] != policy:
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
    fixed = [rows.pop(agent) for agent in FIXED_AGENTS if agent in rows]
    return fixed + list(rows.values())


#: Columns of ``frontier.csv`` (one row per run, budget and evaluation episode).
FRONTIER_COLUMNS = ["agent", "seed", "kind", "budget", "terms", "set", "noise", "index", "c1"]


def summarize_frontier(rows: Sequence[dict[str, Any]], n_actuators: int) -> list[dict[str, Any]]:
    """Per agent, kind, budget, test set and noise: the mean terms per actuator and c1 (mean
    and std over seeds of each seed's mean over parameters). A shared law's terms are every
    actuator's (one law, read at each); a law per actuator's are shared out over them."""
    groups: dict[tuple, dict[Any, list[dict[str, Any]]]] = {}
    for r in rows:
        key = (r["agent"], r["kind"], r["budget"], r["set"], r["noise"])
        groups.setdefault(key, {}).setdefault(r["seed"], []).append(r)
    out = []
    for (agent, kind, budget, set_name, noise), by_seed in groups.items():
        c1 = np.array([np.mean([r["c1"] for r in v]) for v in by_seed.values()])
        terms = np.mean([v[0]["terms"] for v in by_seed.values()])
        shared = AGENTS[agent.split("+")[0]].shared_law
        out.append(
            {
                "agent": agent,
                "kind": kind,
                "budget": budget,
                "set": set_name,
                "noise": noise,
                "n_seeds": len(by_seed),
                "terms_per_actuator": float(terms if shared else terms / n_actuators),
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


#: Columns of a :func:`compare` row: per test set and noise, each side's runs, mean and IQM of
#: c1 with their 95% bootstrap intervals, and ``P(A beats B)`` with its interval and verdict.
COMPARISON_COLUMNS = [
    "set",
    "noise",
    *(f"{column}_{side}" for side in "ab" for column in ("runs", "mean")),
    *(f"mean_{side}_{end}" for side in "ab" for end in ("low", "high")),
    *(f"iqm_{side}" for side in "ab"),
    "p",
    "low",
    "high",
    "verdict",
]


@dataclass(frozen=True)
class Comparison:
    """What :func:`compare` found.

    Attributes:
        sides: Per side (A, B), ``(env, agent label, seeds)`` of its runs.
        differences: ``(config field, value in A, value in B)`` of every field (the seed aside)
            that differs between the sides; a side whose runs disagree on a field gives its
            values joined by ``" | "``.
        rows: One row per test set and noise (:data:`COMPARISON_COLUMNS`).
        cpus: Per side, the CPUs that trained its runs (:func:`provenance.cpus`; ``""`` for a
            fixed law, which no run trains).
    """

    sides: tuple[tuple[str, str, list[int]], tuple[str, str, list[int]]]
    differences: list[tuple[str, str, str]]
    rows: list[dict[str, Any]]
    cpus: tuple[str, str]


def _side(sweep_dir: Path, policy: str) -> tuple[list[dict[str, Any]], list[TrainConfig], str]:
    """The ``policy`` result rows, the configs and the CPUs (:func:`provenance.cpus`) of the
    runs below ``sweep_dir``, refused unless they are finished runs of one agent label on one
    PDE (each seed once)."""
    runs = run_directories(sweep_dir)
    configs = [read_run_config(run) for run in runs]
    for run, config in zip(runs, configs, strict=True):
        done = max((int(r["episode"]) for r in CsvLog(run / "metrics.csv", []).read()), default=0)
        if done < config.episodes:
            raise ValueError(
                f"{run} is not finished (episode {done} of {config.episodes}): resume it, or "
                "compare finished runs only"
            )
    rows = [r for r in collect(sweep_dir) if r["policy"] == policy]
    if not rows:
        raise ValueError(f"{sweep_dir} holds no evaluated run")
    kinds = sorted({(r["env"], r["agent"]) for r in rows})
    if len(kinds) > 1:
        named = ", ".join(f"{agent} on {env}" for env, agent in kinds)
        raise ValueError(
            f"{sweep_dir} holds runs of {len(kinds)} kinds ({named}); point at the runs of one "
            "agent on one PDE"
        )
    return rows, configs, provenance.cpus(runs)


def _fixed_side(agent: str, config: TrainConfig, policy: str) -> list[dict[str, Any]]:
    """The rows of a fixed agent (``zero-action``, ``feedback``) on ``config``'s PDE and
    evaluation plan, as ``policy``'s rows, its agent label naming the feedback's gain."""
    if agent == REFERENCE_AGENT:
        return [{**r, "policy": policy} for r in reference_rows(config)]
    rows = baseline_rows(config)
    if not rows:
        raise ValueError(f"{config.env}: an actuator has no sensor to feed back")
    label = f"{BASELINE_AGENT} (K = {rows[0]['gain']:g}, chosen on the validation set)"
    return [{**r, "agent": label, "policy": policy} for r in rows]


def _flat(data: Mapping[str, Any], prefix: str = "") -> Iterator[tuple[str, Any]]:
    for key, value in data.items():
        if isinstance(value, Mapping):
            yield from _flat(value, f"{prefix}{key}.")
        else:
            yield f"{prefix}{key}", value


def config_differences(
    a: Sequence[TrainConfig], b: Sequence[TrainConfig]
) -> list[tuple[str, str, str]]:
    """``(field, values in a, values in b)`` of every config field (the seed aside) whose
    values differ between the configs ``a`` and ``b`` (dotted paths for sections: ``td3.tau``;
    several values of one side joined by `` | ``)."""

    def values(configs: Sequence[TrainConfig]) -> dict[str, str]:
        seen: dict[str, dict[str, None]] = {}
        for config in configs:
            for key, value in _flat(config.to_dict()):
                seen.setdefault(key, {})[json.dumps(value)] = None
        return {key: " | ".join(v) for key, v in seen.items()}

    left, right = values(a), values(b)
    keys = [k for k in dict.fromkeys([*left, *right]) if k != "seed"]
    return [(k, left.get(k, "-"), right.get(k, "-")) for k in keys if left.get(k) != right.get(k)]


def comparison_table(rows: Sequence[dict[str, Any]]) -> list[str]:
    """The lines of a :func:`compare` table: per set and noise, each side's mean c1 [95%
    interval] and IQM, ``P(A beats B)`` [95% interval] and the verdict, under a header."""
    lines = [f"{'set':<14}{'noise':>6}  {'A':<36}{'B':<36}{'P(A beats B)':<20}verdict"]
    for r in rows:
        a, b = (
            f"{r[f'mean_{k}']:.3g} [{r[f'mean_{k}_low']:.3g}, {r[f'mean_{k}_high']:.3g}], "
            f"{r[f'iqm_{k}']:.3g}"
            for k in "ab"
        )
        p = f"{r['p']:.2f} [{r['low']:.2f}, {r['high']:.2f}]"
        lines.append(f"{r['set']:<14}{r['noise']:>6g}  {a:<36}{b:<36}{p:<20}{r['verdict']}")
    return lines


def compare(sweep_a: str | Path, sweep_b: str | Path, policy: str = "selected") -> Comparison:
    """Whether the runs below ``sweep_a`` beat those below ``sweep_b``: per test set and noise,
    each side's mean and IQM of c1 with their 95% bootstrap intervals over its seeds, and
    ``P(A beats B)`` (a run of A ends an entry with a lower c1 than a run of B) with its
    interval and verdict (:func:`confidence.verdict`), as the report judges the paper's claims.

    Args:
        sweep_a: A directory of runs (searched recursively) of one agent on one PDE.
        sweep_b: Another, of the same PDE and evaluated on the same entries; or
            ``"feedback"`` / ``"zero-action"``: that law on A's PDE and evaluation plan.
        policy: ``"selected"`` or ``"final"``.

    Raises:
        ValueError: A side holds no evaluated run, an unfinished run, or runs of several
            agents or PDEs; the sides are of different PDEs, or they were not evaluated on the
            same entries.
    """
    rows_a, configs_a, cpus_a = _side(Path(sweep_a), policy)
    if str(sweep_b) in FIXED_AGENTS:  # the law no run trains, on A's PDE and protocol
        rows_b, configs_b, cpus_b = _fixed_side(str(sweep_b), configs_a[0], policy), configs_a, ""
    else:
        rows_b, configs_b, cpus_b = _side(Path(sweep_b), policy)
    env_a, env_b = rows_a[0]["env"], rows_b[0]["env"]
    if env_a != env_b:
        raise ValueError(f"{sweep_a} holds runs on {env_a}, {sweep_b} on {env_b}: compare one PDE")
    matrices = {
        side: confidence.score_matrices([{**r, "agent": side} for r in rows])
        for side, rows in (("a", rows_a), ("b", rows_b))
    }
    out = []
    order = {name: i for i, (name, _) in enumerate(HEADLINE_CELLS)}  # interpolation first
    for key, (seeds_a, a) in sorted(
        matrices["a"].items(), key=lambda kv: (order[kv[0][3]], kv[0][4])
    ):
        _, _, _, set_name, noise = key
        other = matrices["b"].get((env_b, "b", policy, set_name, noise))
        if other is None or other[1].shape[1] != a.shape[1]:
            raise ValueError(
                f"{sweep_a} and {sweep_b} were not evaluated on the same entries ({set_name}, "
                f"noise {noise:g}): compare runs of the same evaluation protocol"
            )
        seeds_b, b = other
        p, low, high = confidence.improvement_interval(a, b)
        row: dict[str, Any] = {"set": set_name, "noise": noise}
        for side, seeds, scores in (("a", seeds_a, a), ("b", seeds_b, b)):
            mean_low, mean_high = confidence.interval(scores)
            row |= {
                f"runs_{side}": len(seeds),
                f"mean_{side}": float(confidence.aggregate_mean(scores)),
                f"mean_{side}_low": mean_low,
                f"mean_{side}_high": mean_high,
                f"iqm_{side}": float(confidence.aggregate_iqm(scores)),
            }
        row |= {"p": p, "low": low, "high": high, "verdict": confidence.verdict(low, high)}
        out.append(row)
    sides = tuple(
        (
            rows[0]["env"],
            rows[0]["agent"],
            sorted({int(r["seed"]) for r in rows if r["seed"] != ""}),
        )
        for rows in (rows_a, rows_b)
    )
    return Comparison(sides, config_differences(configs_a, configs_b), out, (cpus_a, cpus_b))
