"""Does each command share the machine fairly? Its wall and user CPU time quiet and beside busy
processes.

For each command: time it on a quiet machine, then beside ``--busy`` processes that spin
(``while True: pass``, started and stopped by this script), ``--repeats`` times each, and print
the medians with their ratios. On ``n`` cores with ``b`` busy processes a single-threaded
command's fair share is ``min(1, n / (b + 1))`` of a core, so its wall time may grow by
``(b + 1) / n`` (1.5x for 2 busy processes on 2 cores) while its user CPU stays the same; a
command whose threads busy-wait for each other burns user CPU as it waits (the ratio of user
times shows it).

The runs it evaluates are trained first, once, into ``--work`` (``train --preset fast`` on KS
and on ``kolmogorov-8x8``). Each command runs as its own process with the environment this
script was started with, so ``OMP_NUM_THREADS=2 python benchmarks/fair_share.py`` measures the
commands with that setting::

    python benchmarks/fair_share.py [--busy 2] [--repeats 2] [--commands evaluate-ks,train-ks]
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

#: The commands measured: name -> ``sparsepolicy`` arguments (``{work}``: the work directory).
COMMANDS = {
    "evaluate-ks": ["evaluate", "{work}/ks-fast"],
    "evaluate-kolmogorov": ["evaluate", "{work}/kolmogorov-fast"],
    "train-ks": ["train", "--env", "ks", "--preset", "fast", "--out", "{tmp}/run", "--quiet"],
    "reproduce-smoke": ["reproduce", "--env", "ks", "--preset", "smoke", "--out", "{tmp}/study"],
    "identify-ks2d": ["identify", "--env", "ks2d-8x8"],  # a fit's least squares: numpy's BLAS
}

#: The runs the evaluations read: directory name -> ``train`` arguments.
RUNS = {
    "ks-fast": ["--env", "ks", "--preset", "fast"],
    "kolmogorov-fast": ["--env", "kolmogorov-8x8", "--preset", "fast"],
}


def timed(argv: list[str]) -> tuple[float, float]:
    """Run ``sparsepolicy argv`` to the end: its wall seconds and user CPU seconds (its own and
    its children's)."""
    command = [sys.executable, "-m", "sparsepolicy.cli", *argv]
    start = time.perf_counter()
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(process.pid, 0)
    wall = time.perf_counter() - start
    if os.waitstatus_to_exitcode(status) != 0:
        raise RuntimeError(f"{' '.join(argv)} failed: {process.stderr.read().decode()[-2000:]}")
    process.stderr.close()
    return wall, usage.ru_utime


def measure(name: str, work: Path, repeats: int) -> list[tuple[float, float]]:
    """``repeats`` timings of the command ``name``, each in a fresh output directory."""
    times = []
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as tmp:
            argv = [a.format(work=work, tmp=tmp) for a in COMMANDS[name]]
            times.append(timed(argv))
    return times


def busy(n: int) -> list[subprocess.Popen]:
    """``n`` processes that spin on a core each until killed."""
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--busy", type=int, default=2, help="busy processes beside each command")
    parser.add_argument("--repeats", type=int, default=2, help="timings per command and load")
    parser.add_argument("--commands", default=",".join(COMMANDS), help="comma-separated names")
    parser.add_argument("--work", default=None, help="directory for the evaluated runs (kept)")
    args = parser.parse_args()
    names = args.commands.split(",")
    unknown = sorted(set(names) - set(COMMANDS))
    if unknown:
        parser.error(f"--commands: unknown {unknown}; choose from {sorted(COMMANDS)}")
    work = Path(args.work or tempfile.mkdtemp(prefix="fair-share-"))
    for run, argv in RUNS.items():
        if not (work / run / "actor.safetensors").exists() and any(
            f"{{work}}/{run}" in COMMANDS[n] for n in names
        ):
            shutil.rmtree(work / run, ignore_errors=True)
            timed(["train", *argv, "--out", str(work / run), "--quiet"])
    threads = {k: v for k, v in os.environ.items() if k.endswith("_THREADS") or "WAIT" in k}
    print(f"{os.cpu_count()} cores; {args.busy} busy processes; medians of {args.repeats}")
    print(f"thread settings in the environment: {threads or 'none'}\n")
    print(
        f"{'command':<22}{'quiet wall':>11}{'user':>8}{'loaded wall':>12}{'user':>8}"
        f"{'x wall':>8}{'x user':>8}"
    )
    for name in names:
        quiet = measure(name, work, args.repeats)
        spinners = busy(args.busy)
        try:
            loaded = measure(name, work, args.repeats)
        finally:
            for p in spinners:
                p.kill()
                p.wait()
        qw, qu = (statistics.median(t[i] for t in quiet) for i in (0, 1))
        lw, lu = (statistics.median(t[i] for t in loaded) for i in (0, 1))
        print(
            f"{name:<22}{qw:>10.1f}s{qu:>7.1f}s{lw:>11.1f}s{lu:>7.1f}s"
            f"{lw / qw:>7.2f}x{lu / qu:>7.2f}x"
        )


if __name__ == "__main__":
    main()
