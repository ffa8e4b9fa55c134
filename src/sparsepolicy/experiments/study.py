"""One study per directory: what a ``reproduce`` directory holds, and whether another call may
add to it.

A study is a PDE, a preset and the sizes of its evaluation sets; its runs are the agents x
seeds trained under it. ``reproduce`` writes the study's identity to ``study.json`` and, before
any work, refuses to add to a directory that holds another study (or runs of the same agent
and seed with another config): the report would mix evaluation sets of other sizes, or train
nothing and report runs that are not the ones asked for. Adding seeds or agents to the same
study resumes it.
"""

from __future__ import annotations

import json
import re
import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from sparsepolicy._atomic import atomic_write_text
from sparsepolicy.experiments.config import read_run_config
from sparsepolicy.experiments.results import config_differences
from sparsepolicy.experiments.sweep import Job

__all__ = ["STUDY_FILE", "StudyMismatch", "check_study", "default_study_directory", "study_key"]

#: The study's identity, in its directory.
STUDY_FILE = "study.json"

#: The config fields that make two runs' evaluations comparable: each run is evaluated on
#: these sets, and the report's intervals pair their entries.
EVALUATION_FIELDS = ("eval_episodes", "validation_episodes", "eval_noise")

#: What ``reproduce`` writes beside ``runs/`` (removed with the runs by ``--overwrite``).
STUDY_OUTPUTS = (
    "runs",
    "figures",
    STUDY_FILE,
    "report.md",
    "report.html",
    "results.csv",
    "results.json",
    "summary.csv",
    "verdicts.csv",
    "frontier.csv",
    "transfer.csv",
)


class StudyMismatch(ValueError):
    """The directory holds another study than the one asked for."""


def default_study_directory(env: str, preset_name: str) -> str:
    """``runs/reproduce-<env>-<preset>``, with every character that a path should not hold
    (the colon of ``module:Factory``) replaced by ``-``."""
    return "runs/" + re.sub(r"[^A-Za-z0-9._-]+", "-", f"reproduce-{env}-{preset_name}")


def study_key(env: str, preset_name: str, jobs: Sequence[Job]) -> dict[str, Any]:
    """The identity of the study of ``jobs``: its PDE, preset and evaluation sizes."""
    evaluation = {f: getattr(jobs[0].config, f) for f in EVALUATION_FIELDS} if jobs else {}
    return {"env": env, "preset": preset_name, "evaluation": evaluation}


def check_study(
    out: str | Path, env: str, preset_name: str, jobs: Sequence[Job], overwrite: bool = False
) -> None:
    """Make ``out`` the directory of the study of ``jobs``, before any of them runs.

    A new (or empty) directory gets the study's ``study.json``; a directory of the same study
    is accepted (its runs resume, new agents and seeds join them); with ``overwrite``, another
    study's files are removed first.

    Raises:
        StudyMismatch: ``out`` holds another study (another PDE, preset or evaluation sizes,
            by its ``study.json`` or by its runs' configs), a run of a job's agent and seed
            with another config, or jobs (of agents under their own presets) with evaluation
            sets of other sizes; the message names what differs and the way out.
    """
    out = Path(out)
    evaluations = {
        job.config.agent: {f: getattr(job.config, f) for f in EVALUATION_FIELDS} for job in jobs
    }
    if len({tuple(v.values()) for v in evaluations.values()}) > 1:
        shown = "; ".join(f"{agent}: {sets}" for agent, sets in evaluations.items())
        raise StudyMismatch(
            f"the agents' presets evaluate on sets of other sizes ({shown}); a study evaluates "
            "every run on the same sets: give the agent the evaluation sizes of the others "
            "(--config), or run it in a study of its own"
        )
    key = study_key(env, preset_name, jobs)
    if overwrite:
        for name in STUDY_OUTPUTS:
            path = out / name
            if path.is_dir():
                shutil.rmtree(path)
            elif path.exists():
                path.unlink()
    problems = _key_differences(out, key) + _run_differences(out, jobs)
    if problems:
        raise StudyMismatch(
            f"{out} holds another study: {'; '.join(problems[:6])}"
            + (f"; and {len(problems) - 6} more" if len(problems) > 6 else "")
            + ". Give this study another --out, or pass --overwrite to replace that one"
        )
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / STUDY_FILE, json.dumps(key, indent=2) + "\n")


def _key_differences(out: Path, key: dict[str, Any]) -> list[str]:
    """What differs between ``key`` and the study in ``out``: its ``study.json`` where it
    has one, and the evaluation sizes of every run it holds (a directory written before
    ``study.json`` existed has runs only)."""
    problems = []
    path = out / STUDY_FILE
    held = json.loads(path.read_text()) if path.is_file() else {}
    for field in ("env", "preset"):
        if field in held and held[field] != key[field]:
            problems.append(f"{field} {held[field]!r} there, {key[field]!r} asked")
    runs: dict[tuple[str, Any], list[str]] = {}  # (field, value there) -> the runs
    for config_path in sorted((out / "runs").glob("*/*/seed-*/config.json")):
        data = json.loads(config_path.read_text())
        for field, value in key["evaluation"].items():
            if field in data and data[field] != value:
                run = str(config_path.parent.relative_to(out))
                runs.setdefault((field, data[field]), []).append(run)
    for (field, held), names in runs.items():
        many = f"{len(names)} runs ({names[0]}, ...) have"
        which = f"{names[0]} has" if len(names) == 1 else many
        problems.append(f"{which} {field} {held}, this study {key['evaluation'][field]}")
    return problems


def _run_differences(out: Path, jobs: Sequence[Job]) -> list[str]:
    """The jobs whose run directory holds a run of another config, with the fields that
    differ."""
    problems = []
    for job in jobs:
        if not (Path(job.run_dir) / "config.json").is_file():
            continue
        fields = config_differences([read_run_config(job.run_dir)], [job.config])
        if fields:
            shown = ", ".join(f"{f} {a} there, {b} asked" for f, a, b in fields[:3])
            problems.append(f"{Path(job.run_dir).relative_to(out)}: {shown}")
    return problems
