"""Run directories: atomic files, CSV logs that survive a crash, safe checkpoints.

Layout of a run directory::

    config.json       the resolved TrainConfig
    provenance.json   the code that began the run and each that resumed it
    timing.json       the seconds its training took, summed over the calls that trained it
    metrics.csv       one row per collected batch of episodes
    eval.csv          one row per (evaluation, set, noise, parameter)
    checkpoint.pt     latest checkpoint (torch.save, loaded with weights_only=True)
    actor.safetensors the final actor (sparsepolicy.policies.save_actor)
    equations.txt     the current control laws (polynomial agents)
    actor_selected.safetensors, equations_selected.txt
                      the actor selected on the validation set
    tb/               TensorBoard event files (if tensorboard is installed)
    .lock             held (flock) by the one process that writes the directory

A run directory is owned by one process at a time (:func:`run_lock`), and its logs always say
what its checkpoint says happened: a run that starts without a checkpoint starts from empty
logs (:func:`clear_run`), a resumed one drops the rows written after its checkpoint.
"""

from __future__ import annotations

import contextlib
import csv
import fcntl
import io
import json
import os
import shutil
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import torch

from sparsepolicy._atomic import atomic_write_bytes, atomic_write_text

__all__ = [
    "RUN_FILES",
    "CsvLog",
    "RunDirectoryBusy",
    "atomic_write_bytes",
    "atomic_write_text",
    "clear_run",
    "load_checkpoint",
    "read_train_seconds",
    "run_lock",
    "save_checkpoint",
    "write_train_seconds",
]

#: What a run writes into its directory (besides ``config.json`` and the lock).
RUN_FILES = (
    "metrics.csv",
    "eval.csv",
    "checkpoint.pt",
    "actor.safetensors",
    "actor_selected.safetensors",
    "equations.txt",
    "equations_selected.txt",
    "teacher.safetensors",
    "distillation.json",
    "pruning.json",
    "init.json",
    "provenance.json",
    "timing.json",
    "tb",
)


class RunDirectoryBusy(ValueError):
    """The run directory is being written by another process."""


@contextlib.contextmanager
def run_lock(run_dir: Path) -> Iterator[None]:
    """Own ``run_dir`` for the block: an exclusive ``flock`` on ``run_dir/.lock``.

    The lock belongs to the open file, so the OS releases it when the process dies, however it
    dies (no stale locks after ``kill -9``).

    Raises:
        RunDirectoryBusy: another process holds it (its pid is in the message).
    """
    run_dir = Path(run_dir)
    if run_dir.exists() and not run_dir.is_dir():
        raise ValueError(f"{run_dir} is a file, not a run directory")
    run_dir.mkdir(parents=True, exist_ok=True)
    fd = os.open(run_dir / ".lock", os.O_RDWR | os.O_CREAT, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = os.read(fd, 32).decode(errors="replace").strip() or "unknown"
        os.close(fd)
        raise RunDirectoryBusy(
            f"{run_dir} is being written by another process (pid {holder}); wait for it to "
            "finish or pick another --out"
        ) from None
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield
    finally:
        os.close(fd)  # releases the lock


def clear_run(run_dir: Path) -> None:
    """Remove everything a run wrote into ``run_dir`` (``RUN_FILES``), before a fresh start."""
    for name in RUN_FILES:
        path = Path(run_dir) / name
        if path.is_dir():
            shutil.rmtree(path)
        elif path.exists():
            path.unlink()


def save_checkpoint(path: Path, payload: Mapping[str, Any]) -> None:
    """Atomically save a checkpoint of tensors and plain Python values."""
    buffer = io.BytesIO()
    torch.save(dict(payload), buffer)
    atomic_write_bytes(path, buffer.getvalue())


def load_checkpoint(path: Path) -> dict[str, Any]:
    """Load a checkpoint without executing code (``weights_only=True``).

    Raises:
        ValueError: the file is missing, truncated or not a checkpoint.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"no checkpoint at {path}")
    try:
        return torch.load(path, weights_only=True)
    except Exception as err:
        raise ValueError(f"cannot load checkpoint {path}: {err}") from err


class CsvLog:
    """An append-only CSV file with a fixed header, flushed and fsynced per row.

    Args:
        path: The CSV file.
        columns: Column names.
    """

    def __init__(self, path: Path, columns: Sequence[str]):
        self.path = Path(path)
        self.columns = list(columns)
        if not self.path.exists():
            atomic_write_text(self.path, ",".join(self.columns) + "\n")

    def append(self, rows: Sequence[Mapping[str, Any]]) -> None:
        """Append rows (missing keys are written empty)."""
        with open(self.path, "a", newline="") as f:
            # "\n", as truncate_after writes: a resumed file is byte-identical to a fresh one
            writer = csv.DictWriter(f, self.columns, extrasaction="raise", lineterminator="\n")
            for row in rows:
                writer.writerow({k: _fmt(row.get(k, "")) for k in self.columns})
            f.flush()
            os.fsync(f.fileno())

    def read(self) -> list[dict[str, str]]:
        """All complete rows (a row cut by a crash is dropped)."""
        with open(self.path, newline="") as f:
            text = f.read()
        if text and not text.endswith("\n"):
            text = text[: text.rfind("\n") + 1]
        return list(csv.DictReader(io.StringIO(text)))

    def truncate_after(self, key: str, last: int) -> None:
        """Keep only complete rows with ``int(row[key]) <= last`` (used on resume)."""
        rows = [r for r in self.read() if int(r[key]) <= last]
        out = io.StringIO()
        writer = csv.DictWriter(out, self.columns, lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
        atomic_write_text(self.path, out.getvalue())


def _fmt(value: Any) -> Any:
    if isinstance(value, float):
        return repr(value)  # round-trips exactly: bit-identical runs give identical files
    return value


def write_json(path: Path, data: Mapping[str, Any]) -> None:
    """Atomically write pretty JSON."""
    atomic_write_text(path, json.dumps(data, indent=2, sort_keys=True) + "\n")


def write_train_seconds(run_dir: Path, seconds: float) -> None:
    """Record the wall time of a run's training up to its latest checkpoint (``timing.json``,
    written beside each checkpoint, so a resumed call adds its own to what the checkpoint
    holds; the logs, compared byte for byte with an uninterrupted run's, carry no time)."""
    write_json(Path(run_dir) / "timing.json", {"train_seconds": float(seconds)})


def read_train_seconds(run_dir: Path) -> float | None:
    """The wall time in seconds of a run's training, summed over the calls that trained and
    resumed it up to its latest checkpoint; ``None`` for a run trained before it was recorded.

    Raises:
        ValueError: ``timing.json`` is not a mapping with a number ``train_seconds``.
    """
    path = Path(run_dir) / "timing.json"
    if not path.exists():
        return None
    try:
        seconds = json.loads(path.read_text())["train_seconds"]
    except (json.JSONDecodeError, KeyError, TypeError) as err:
        raise ValueError(f"{path} must hold {{'train_seconds': <seconds>}}: {err}") from err
    if isinstance(seconds, bool) or not isinstance(seconds, (int, float)):
        raise ValueError(f"{path}: train_seconds must be a number, got {seconds!r}")
    return float(seconds)
