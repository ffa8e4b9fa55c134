"""What code trained a run: the package version, the git commit of its source, the versions of
the libraries that decide the numbers, the interpreter and the machine.

A run writes ``provenance.json`` when it starts and appends an entry each time it is resumed;
resuming with other code warns (or, with ``strict``, refuses), so a run is never silently
finished by code other than the code that began it. So does resuming a run whose matmul
precision is ``"auto"`` on a CPU that resolves it otherwise (bf16 with AMX, fp32 without).
"""

from __future__ import annotations

import functools
import json
import platform
import subprocess
import warnings
from collections import Counter
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from sparsepolicy.experiments.runs import write_json

__all__ = [
    "CODE_KEYS",
    "ProvenanceMismatch",
    "code_changes",
    "cpus",
    "current",
    "precision_change",
    "read",
    "record",
]

#: The entries that identify the code; the machine may change between sessions of one run.
CODE_KEYS = ("sparsepolicy", "git_commit", "git_dirty", "torch", "numpy", "gymnasium", "python")


class ProvenanceMismatch(ValueError):
    """A run would be resumed by other code than the code that began it."""


@functools.cache
def current() -> dict[str, Any]:
    """The provenance of this process (computed once)."""
    import gymnasium
    import numpy
    import torch

    from sparsepolicy import __version__
    from sparsepolicy._hardware import cpu_description

    commit, dirty = _git_state(Path(__file__).resolve().parent)
    return {
        "sparsepolicy": __version__,
        "git_commit": commit,
        "git_dirty": dirty,
        "torch": torch.__version__,
        "numpy": numpy.__version__,
        "gymnasium": gymnasium.__version__,
        "python": platform.python_version(),
        "machine": f"{platform.platform()} {platform.processor() or platform.machine()}",
        # what "auto" matmul precision resolves to follows from it (bf16 with AMX)
        "cpu": cpu_description(),
    }


def _git_state(source: Path) -> tuple[str | None, bool | None]:
    """``(commit, dirty)`` of the git checkout holding ``source``, or ``(None, None)``."""
    try:
        commit = subprocess.run(
            ["git", "-C", str(source), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=10,
        )
        if commit.returncode != 0:
            return None, None
        status = subprocess.run(
            ["git", "-C", str(source), "status", "--porcelain", "--untracked-files=no", "."],
            capture_output=True,
            text=True,
            timeout=10,
        )
    except (OSError, subprocess.TimeoutExpired):
        return None, None
    return commit.stdout.strip(), bool(status.stdout.strip())


def read(run_dir: str | Path) -> dict[str, Any] | None:
    """A run's ``provenance.json`` (``{"created": ..., "resumed": [...]}``), or ``None``."""
    path = Path(run_dir) / "provenance.json"
    if not path.exists():
        return None
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ValueError(f"{path} is not valid JSON: {err}") from err
    if not isinstance(data, dict) or not isinstance(data.get("created"), dict):
        raise ValueError(f"{path} must hold a mapping with a 'created' entry")
    return data


def code_changes(run_dir: str | Path) -> str:
    """How the code that began the run differs from this process's (``""``: the same, or the
    run has no ``provenance.json``), e.g. ``"sparsepolicy 0.1.0 -> 0.2.0"``."""
    data = read(run_dir)
    if data is None:
        return ""
    began, now = data["created"], current()
    return ", ".join(f"{k} {began.get(k)} -> {now[k]}" for k in CODE_KEYS if began.get(k) != now[k])


def cpus(run_dirs: Iterable[str | Path]) -> str:
    """The CPUs that began the runs, as counts, e.g. ``"AVX2 (4 runs), AVX512 (4 runs)"``:
    torch's vector instruction set (:func:`sparsepolicy._hardware.cpu_description`).
    numpy and torch pick their kernels by it, so the same seed trained on another gives other
    numbers (numpy's AVX-512 paths against its AVX2 ones change a KS run's last bits, and KS
    is chaotic); ``unknown`` for a run without ``provenance.json``."""
    counts = Counter(
        data["created"].get("cpu", "unknown") if (data := read(run)) else "unknown"
        for run in run_dirs
    )
    return ", ".join(f"{cpu} ({n} run{'s' * (n > 1)})" for cpu, n in sorted(counts.items()))


def precision_change(run_dir: str | Path) -> str:
    """How ``"auto"`` matmul precision resolves here against where the run began (``""``: the
    same, or no ``provenance.json``), e.g. ``"bfloat16 (AVX512+AMX) -> float32 (AVX2)"``."""
    data = read(run_dir)
    if data is None or "cpu" not in data["created"]:
        return ""
    from sparsepolicy._hardware import auto_precision

    began, now = data["created"]["cpu"], current()["cpu"]
    if auto_precision(began) == auto_precision(now):
        return ""
    return f"{auto_precision(began)} ({began}) -> {auto_precision(now)} ({now})"


def record(
    run_dir: str | Path, resumed: bool, strict: bool = False, auto_precision: bool = False
) -> None:
    """Write this process's provenance into the run: ``created`` on a fresh start, one more
    ``resumed`` entry on a resume.

    Args:
        run_dir: The run directory.
        resumed: Whether the run is resumed.
        strict: Refuse, rather than warn, to resume a run begun by other code.
        auto_precision: The run's config sets a matmul precision to ``"auto"``: resuming on a
            CPU where it resolves otherwise (``precision_change``) counts as other code.

    Raises:
        ProvenanceMismatch: ``strict`` and the run was begun by other code.
    """
    from sparsepolicy._memory import allocator_settings
    from sparsepolicy._threads import thread_settings

    # settable per process, so not cached
    now = {**current(), "threads": thread_settings(), "allocator": allocator_settings()}
    data = read(run_dir) if resumed else None
    if data is None:
        data = {"created": now, "resumed": []}
    else:
        what = code_changes(run_dir)
        if auto_precision and (change := precision_change(run_dir)):
            what = ", ".join(filter(None, (what, f"auto precision {change}")))
        if what:
            message = f"{run_dir} was begun by other code than this ({what})"
            if strict:
                raise ProvenanceMismatch(message + "; resume it with that code or start anew")
            warnings.warn(message + "; resuming anyway", stacklevel=3)
        data["resumed"].append(now)
    write_json(Path(run_dir) / "provenance.json", data)
