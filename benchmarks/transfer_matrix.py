"""Zero-shot transfer of shared laws across domain sizes: runs trained on one PDE, their
selected laws evaluated on others of the family with each PDE's own protocol (its test sets,
resets and sensor noise), beside each PDE's zero action.

    python benchmarks/transfer_matrix.py runs/ks-local-s1 runs/ks-local-s7 \\
        --envs ks,ks-44,ks-88,ks-176,ks-352

prints one row per evaluation PDE: the zero action's c1 and the laws' c1 (mean ± std over the
runs given, each run's mean over the test set) on interpolation and extrapolation, clean and
noisy, then each run's own row. The same numbers come from
``sparsepolicy evaluate RUN --env E --policy selected``.
"""

from __future__ import annotations

import argparse

import numpy as np

from sparsepolicy.envs import pde_entry
from sparsepolicy.experiments.config import TrainConfig, read_run_config
from sparsepolicy.experiments.evaluate import evaluate_run, zero_action_rows
from sparsepolicy.experiments.results import HEADLINE_CELLS


def cells(rows: list[dict]) -> list[float]:
    """Mean c1 per (test set, noisy) of one policy's evaluation rows, in the headline's order
    (``results.HEADLINE_CELLS``)."""
    return [
        float(np.mean([r["c1"] for r in rows if r["set"] == s and (r["noise"] > 0) == noisy]))
        for s, noisy in HEADLINE_CELLS
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", help="run directories of shared-law agents")
    parser.add_argument("--envs", required=True, help="comma-separated PDEs to evaluate on")
    parser.add_argument("--policy", choices=("selected", "final"), default="selected")
    args = parser.parse_args()
    envs = [pde_entry(e).name for e in args.envs.split(",") if e]
    trained_on = sorted({read_run_config(r).env for r in args.runs})
    header = "c1 interp clean | interp noisy | extrap clean | extrap noisy"
    print(f"{args.policy} laws trained on {', '.join(trained_on)}, {len(args.runs)} runs")
    print(f"{'evaluated on':<10} {'actuators':>9}  {'zero action: ' + header:<64}  laws: {header}")
    per_run = []
    for env in envs:
        base = TrainConfig.from_dict({"env": env}, read_run_config(args.runs[0]))
        zero = cells([r for r in zero_action_rows(base) if r["set"] != "validation"])
        laws = np.array([cells(evaluate_run(r, which=args.policy, env=env)) for r in args.runs])
        per_run.append(laws)
        shown = "  ".join(
            f"{m:.3f} ± {s:.3f}" for m, s in zip(laws.mean(0), laws.std(0), strict=True)
        )
        actuators = pde_entry(env).pde.n_actuators
        print(f"{env:<10} {actuators:>9}  {'  '.join(f'{z:6.3f}' for z in zero):<64}  {shown}")
    print("\nper run (c1 interpolation / extrapolation, clean)")
    print(f"{'run':<40}" + "".join(f"{e:>16}" for e in envs))
    for i, run in enumerate(args.runs):
        print(f"{run:<40}" + "".join(f"{m[i, 0]:>8.3f}/{m[i, 2]:<7.3f}" for m in per_run))


if __name__ == "__main__":
    main()
