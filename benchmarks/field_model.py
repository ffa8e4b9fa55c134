"""A law from 2,000 real control steps: a PDE (KS; ``--env ks2d-8x8``) identified as a field
model, the shared law trained inside it, scored on the true PDE, against the same trainer on
the true PDE (``--preset fast``).

Per seed (1, 7, 92, 256), in one run:

1. **model S**: ``l0-local-model-apg`` (``fast``'s settings) spends ``--steps`` real control
   steps of the PDE on its field model (eight episodes fit the model, a ninth measures it),
   which steps on ``S`` solver sub-steps (``--substeps``, default ``auto``: the fewest its
   sub-step control accepts on the data, else the count that takes the fewest over it; the
   PDE's own solver takes 15), then
   ``l0-local-apg``'s trainer learns inside the model and selects on the model's validation
   episodes (model steps, not real ones);
2. **native** (the baseline, the product's quickest law): the same trainer and preset on the
   true PDE, where its training and validation episodes are real control steps.

Each path runs in a fresh process of its own, timed from the identification (or the
training) to the saved law, so neither finds the other's cached transients or compiled
kernels. Both selected laws are scored on the true PDE's validation set and its test sets
(clean and with sensor noise 0.25).
Real steps count learning and selection on the true env (shared/SPEC.md section 10); the test
sets are not counted. Prints one row per seed and path, then the medians.

::

    python benchmarks/field_model.py [--env ks] [--seeds 1,7,92,256] [--steps 2000]
        [--substeps auto,15] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from sparsepolicy._threads import set_threads
from sparsepolicy.experiments.confidence import interval
from sparsepolicy.experiments.config import AGENTS, preset, read_run_config
from sparsepolicy.experiments.evaluate import evaluate_run
from sparsepolicy.experiments.runs import CsvLog
from sparsepolicy.experiments.train import train


def real_steps_of(run: Path) -> int:
    """The run's real control steps: its last metrics row, plus the validation episodes of
    the evaluation at that row (a row counts the evaluations before it)."""
    config = read_run_config(run)
    last = CsvLog(run / "metrics.csv", []).read()[-1]
    validation = [
        r
        for r in CsvLog(run / "eval.csv", []).read()
        if r["set"] == "validation" and r["episode"] == last["episode"] and r["noise"] == "0.0"
    ]
    # inside a model the validation episodes are the model's (a Dyna agent's, the env's)
    in_model = AGENTS[config.agent].model
    pde = config.pde_entry.pde  # a PDE's episode is its time line, a task's its own limit
    own = pde.max_episode_steps if config.pde_entry.is_task else pde.timeline.n_control_steps
    length = config.max_episode_steps or own
    return int(last["real_steps"]) + (0 if in_model else length * len(validation))


def scores(run: Path, env: str = "ks") -> dict[str, float]:
    """Mean c1 of the selected law on the true ``env``'s validation set (clean: what a
    default is chosen on) and its test sets, clean and noisy."""
    rows = evaluate_run(run, which="selected", env=env)
    validation = [r["c1"] for r in rows if r["set"] == "validation" and r["noise"] == 0.0]
    out = {"valid.": float(np.mean(validation))}
    for name in ("interpolation", "extrapolation"):
        for noise, label in ((0.0, "clean"), (0.25, "noisy")):
            values = [r["c1"] for r in rows if r["set"] == name and r["noise"] == noise]
            out[f"{name[:6]}. {label}"] = float(np.mean(values))
    return out


def one_path(path: str, env: str, seed: int, steps: int, out: Path) -> None:
    """Train one path's law into ``out`` and write its wall and CPU time (identification
    included) and real control steps to ``out / "cost.json"``: run in a process of its own,
    so no path finds another's cached transients or compiled kernels. The CPU time is the
    process's, which another job on the machine inflates less than the wall time."""
    start, cpu = time.perf_counter(), time.process_time()
    if path.startswith("model"):  # one agent identifies the model ("model <sub-steps>") and
        # trains inside it, with fast's settings
        substeps = path.split()[1]
        substeps = substeps if substeps == "auto" else int(substeps)
        agent = dict(agent="l0-local-model-apg", model_real_steps=steps, model_substeps=substeps)
        run = train(preset("default", env, seed=seed, **agent), out)
        real = int(CsvLog(run / "metrics.csv", []).read()[-1]["real_steps"])  # the model's
    else:
        real = real_steps_of(train(preset("fast", env, seed=seed), out))
    cost = {
        "wall": time.perf_counter() - start,
        "cpu": time.process_time() - cpu,
        "real_steps": real,
    }
    (out / "cost.json").write_text(json.dumps(cost))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--env", default="ks")
    parser.add_argument("--seeds", default="1,7,92,256")
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument(
        "--substeps",
        default="auto",
        help="the field models' solver sub-steps (auto or integers), one path each",
    )
    parser.add_argument("--out", help="keep the runs here (a finished one is not rerun)")
    parser.add_argument("--one", nargs=3, metavar=("PATH", "SEED", "OUT"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    set_threads(1)
    if args.one:
        one_path(args.one[0], args.env, int(args.one[1]), args.steps, Path(args.one[2]))
        return
    table = []
    with tempfile.TemporaryDirectory() as tmp:
        paths = [f"model {s.strip()}" for s in args.substeps.split(",")] + ["native"]
        for seed in (int(s) for s in args.seeds.split(",")):
            for path in paths:
                out = Path(args.out or tmp) / f"{path.replace(' ', '-')}-{seed}"
                command = [sys.executable, __file__, "--env", args.env, "--steps", str(args.steps)]
                if not (out / "cost.json").exists():  # a run of an earlier call is kept
                    subprocess.run([*command, "--one", path, str(seed), str(out)], check=True)
                cost = json.loads((out / "cost.json").read_text())
                times = {"wall s": cost["wall"], "cpu s": cost.get("cpu", float("nan"))}
                table.append((path, seed, cost["real_steps"], times, scores(out, args.env)))
                print(f"# {path}, seed {seed}: {cost['wall']:.1f} s", flush=True)
    print_table(table)


def print_table(table: list) -> None:
    """``(path, seed, real steps, timings, scores)`` rows as a markdown table, one row per
    seed and path, then each path's medians and, over several seeds, its means with their
    95% bootstrap intervals over the seeds (:func:`~sparsepolicy.experiments.confidence.
    interval`; the benchmarks of laws from few real steps). ``timings``: seconds by column
    name (``{"wall s": ...}``; the field-model benchmark's identification is included)."""
    timed, columns = list(table[0][3]), list(table[0][4])
    print("| path | seed | real control steps | " + " | ".join(timed + columns) + " |")
    print("|---|---:|---:|" + "---:|" * (len(timed) + len(columns)))
    for path, seed, steps, seconds, score in table:
        cells = [f"{seconds[c]:.1f}" for c in timed] + [f"{score[c]:.4f}" for c in columns]
        print(f"| {path} | {seed} | {steps:,} | " + " | ".join(cells) + " |")
    for path in dict.fromkeys(r[0] for r in table):
        rows = [r for r in table if r[0] == path]
        cells = [f"{statistics.median(r[3][c] for r in rows):.1f}" for c in timed]
        cells += [f"{statistics.median(r[4][c] for r in rows):.4f}" for c in columns]
        steps = statistics.median(r[2] for r in rows)
        print(f"| {path}, median | - | {steps:,.0f} | " + " | ".join(cells) + " |")
    for path in dict.fromkeys(r[0] for r in table):
        rows = [r for r in table if r[0] == path]
        if len(rows) < 2:
            continue
        cells = ["-"] * len(timed)
        for c in columns:
            seeds = np.array([[r[4][c]] for r in rows])  # (runs, 1): a seed's set mean
            low, high = interval(seeds)
            cells.append(f"{seeds.mean():.4f} [{low:.4f}, {high:.4f}]")
        print(f"| {path}, mean [95%] | - | - | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
