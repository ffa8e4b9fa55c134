"""A law from 2,000 real control steps: KS identified as a field model, the shared law trained
inside it, scored on the true KS, against the same trainer on the true KS (``--preset fast``).

Per seed (1, 7, 92, 256), in one run:

1. **model**: ``identify`` spends ``--steps`` real control steps of KS (seven eighths fit the
   model, one eighth measures it), then ``l0-local-apg`` with the ``fast`` preset trains inside
   the model and selects on the model's validation episodes (model steps, not real ones);
2. **native** (the baseline, the product's quickest law): the same trainer and preset on the
   true KS, where its training and validation episodes are real control steps.

Both selected laws are scored on the true KS's test sets (clean and with sensor noise 0.25).
Real steps count learning and selection on the true env (shared/SPEC.md section 10); the test
sets are not counted. Prints one row per seed and path, then the medians.

::

    python benchmarks/field_model.py [--seeds 1,7,92,256] [--steps 2000]
"""

from __future__ import annotations

import argparse
import csv
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from sparsepolicy.experiments.config import preset
from sparsepolicy.experiments.evaluate import evaluate_run
from sparsepolicy.experiments.identify import identify, register_model
from sparsepolicy.experiments.train import train


def real_steps_of(run: Path) -> int:
    """Control steps a run took on its env: its training rounds and its validation episodes."""
    with open(run / "metrics.csv") as f:
        training = sum(int(r["env_steps"]) for r in csv.DictReader(f))
    with open(run / "eval.csv") as f:
        rows = [r for r in csv.DictReader(f) if r["set"] == "validation"]
    return training + len(rows) * 1000  # KS's validation episodes: 1000 control steps each


def scores(run: Path, env: str = "ks") -> dict[str, float]:
    """Mean c1 of the selected law on the true ``env``'s test sets, clean and noisy."""
    rows = evaluate_run(run, which="selected", env=env)
    out = {}
    for name in ("interpolation", "extrapolation"):
        for noise, label in ((0.0, "clean"), (0.25, "noisy")):
            values = [r["c1"] for r in rows if r["set"] == name and r["noise"] == noise]
            out[f"{name[:6]}. {label}"] = float(np.mean(values))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", default="1,7,92,256")
    parser.add_argument("--steps", type=int, default=2000)
    args = parser.parse_args()
    torch.set_num_threads(1)
    seeds = [int(s) for s in args.seeds.split(",")]
    table = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in seeds:
            start = time.perf_counter()
            identification = identify("ks", args.steps, seed=seed)
            register_model(identification.fit.pde, "ks")
            run = train(preset("fast", "ks-model", seed=seed), Path(tmp) / f"model-{seed}")
            wall = time.perf_counter() - start
            table.append(("model", seed, identification.real_steps, wall, scores(run)))
            start = time.perf_counter()
            run = train(preset("fast", "ks", seed=seed), Path(tmp) / f"native-{seed}")
            wall = time.perf_counter() - start
            table.append(("native", seed, real_steps_of(run), wall, scores(run)))
    print_table(table, "wall s (fit + train)")


def print_table(table: list, wall: str = "wall s") -> None:
    """``(path, seed, real steps, wall seconds, scores)`` rows as a markdown table, one row per
    seed and path, then each path's medians (the benchmarks of laws from few real steps)."""
    columns = list(table[0][4])
    print(f"| path | seed | real control steps | {wall} | " + " | ".join(columns) + " |")
    print("|---|---:|---:|---:|" + "---:|" * len(columns))
    for path, seed, steps, seconds, score in table:
        cells = " | ".join(f"{score[c]:.4f}" for c in columns)
        print(f"| {path} | {seed} | {steps:,} | {seconds:.1f} | {cells} |")
    for path in dict.fromkeys(r[0] for r in table):
        rows = [r for r in table if r[0] == path]
        cells = " | ".join(f"{statistics.median(r[4][c] for r in rows):.4f}" for c in columns)
        steps = statistics.median(r[2] for r in rows)
        seconds = statistics.median(r[3] for r in rows)
        print(f"| {path}, median | - | {steps:,.0f} | {seconds:.1f} | {cells} |")


if __name__ == "__main__":
    main()
