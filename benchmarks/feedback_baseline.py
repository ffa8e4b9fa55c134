"""The strongest one-term law: every actuator against its own sensor, up to the actuators' bound.

``a_i = -tanh(K s_i)``, with ``s_i`` the sensor at actuator ``i``'s peak (or, where no sensor
sits there, as on CDR, the mean of the two nearest ones), for each gain ``K`` of ``--gains``
(``sparsepolicy.experiments.baselines``). The report's ``feedback`` row is the gain that the
validation set selects (the best mean clean return, as the protocol selects a run's policy);
here every gain is scored on the protocol's test sets, clean and with the sensor noise. With
``--runs``, the selected policies of those runs are scored in the same call, on the same
entries, beside it: what a learned law adds to proportional feedback. A shared-law run trained
on another PDE of the family (``ks`` runs with ``--env ks-176``) is scored zero-shot, its law
rebuilt on this PDE's layout (``evaluate.transferred_policy``).

    python benchmarks/feedback_baseline.py --env ks [--gains 1,3,10,30,100] [--runs DIR ...]
        [--test-sets-only]

Gain 0 is the zero action. ``--test-sets-only`` leaves out the training grid and the validation
set (and so the selection): on a PDE whose every parameter costs a long warm-up (the HydroGym
Kolmogorov flows: 2,500 solver steps on 64 x 64 each) it halves the parameters to warm up.

prints one row per policy: the clean return on the training grid (the mean over its points:
what a learner on this PDE maximises), the clean validation return, c1 on interpolation and
extrapolation (clean / noisy), and alpha c2 (the action's share of the cost) on clean
interpolation.
"""

from __future__ import annotations

import argparse

import numpy as np

from sparsepolicy._threads import set_threads
from sparsepolicy.envs import pde_entry
from sparsepolicy.experiments import preset
from sparsepolicy.experiments.baselines import FEEDBACK_GAINS, actuator_sensors, feedback_policy
from sparsepolicy.experiments.evaluate import (
    evaluate_policy,
    evaluation_plan,
    load_run_policy,
    transferred_policy,
)

CELLS = [("interpolation", False), ("interpolation", True)]
CELLS += [("extrapolation", False), ("extrapolation", True)]


def score(env_id, policy, plan) -> dict:
    """Training-grid and validation returns, c1 per cell of :data:`CELLS`, alpha c2 on clean
    interpolation (``plan``: :func:`evaluation_plan` after a ``"training grid"`` entry)."""
    rows = evaluate_policy(env_id, policy, plan)

    def mean(key, set_name, noisy):
        values = [r[key] for r in rows if r["set"] == set_name and (r["noise"] > 0) == noisy]
        return float(np.mean(values)) if values else float("nan")  # a set left out

    return {
        "training": mean("return", "training grid", False),
        "validation": mean("return", "validation", False),
        "c1": [mean("c1", s, n) for s, n in CELLS],
        "alpha_c2": mean("alpha_c2", "interpolation", False),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="ks")
    parser.add_argument("--gains", default=",".join(f"{g:g}" for g in FEEDBACK_GAINS))
    parser.add_argument("--runs", nargs="*", default=[], help="run directories to score beside")
    parser.add_argument(
        "--test-sets-only", action="store_true", help="no training grid, no validation"
    )
    args = parser.parse_args()
    set_threads(1)
    entry = pde_entry(args.env)
    config = preset("default", entry.name)
    plan = [("training grid", entry.pde.parameters.grid_points(), 0.0)]
    plan += evaluation_plan(entry.pde.parameters, config)
    if args.test_sets_only:
        plan = [cell for cell in plan if cell[0] not in ("training grid", "validation")]
    weights = actuator_sensors(entry.pde)
    if weights is None:
        raise SystemExit(f"{args.env}: an actuator has no sensor at its peak")
    scored = []
    for gain in [float(g) for g in args.gains.split(",")]:
        scored.append(
            (f"feedback K={gain:g}", score(entry.env_id, feedback_policy(weights, gain), plan))
        )
    if not args.test_sets_only:
        best = max(range(len(scored)), key=lambda i: scored[i][1]["validation"])
        scored[best] = (scored[best][0] + " (selected)", scored[best][1])
    for run in args.runs:
        policy, law, run_config = load_run_policy(run, "selected")
        name = f"{run_config.agent} seed {run_config.seed}"
        if run_config.env != entry.name:
            try:
                policy, _ = transferred_policy(law, run_config, entry.name)
            except ValueError as err:
                raise SystemExit(f"{run}: {err}") from err
            name += f" ({run_config.env})"
        scored.append((name, score(entry.env_id, policy, plan)))
    noise = config.eval_noise
    print(f"{args.env}: c1 on the protocol's test sets, clean / sensor noise {noise:g}")
    print(
        f"{'policy':<34}{'training return':>16}{'validation return':>18}{'interpolation':>18}"
        f"{'extrapolation':>18}{'alpha c2':>10}"
    )
    for name, s in scored:
        c1 = s["c1"]
        print(
            f"{name:<34}{s['training']:>16.2f}{s['validation']:>18.2f}{c1[0]:>10.4f} / "
            f"{c1[1]:<6.4f}{c1[2]:>10.4f} / {c1[3]:<6.4f}{s['alpha_c2']:>10.4f}"
        )
    runs = [s for name, s in scored if not name.startswith("feedback")]
    if runs:
        c1 = np.mean([s["c1"] for s in runs], axis=0)
        print(
            f"{'the runs, mean':<34}{'':>34}{c1[0]:>10.4f} / {c1[1]:<6.4f}{c1[2]:>10.4f} / "
            f"{c1[3]:<6.4f}"
        )


if __name__ == "__main__":
    main()
