"""Re-check the defaults that were chosen from 4-seed means against their alternatives, with
intervals (the claims issue): each check trains (or prunes) both arms on the same seeds and
prints ``sparsepolicy compare``'s table, the default as B.

- ``actor-step``: the shared KS law's actor step, 3e-4 (the paper's) against its default 1e-3;
- ``time-limit``: the KS learner's time limit, ``time-to-go`` against its default ``bootstrap``
  (``l0-poly-td3``, where it was chosen);
- ``ks-prune``: those bootstrap runs pruned to 5 terms per actuator, ``greedy`` against KS's
  default ``contribution``;
- ``cdr-prune``: CDR ``l0-poly-td3`` runs pruned to 10 per actuator, ``contribution`` against
  CDR's default ``greedy``.

    python benchmarks/recheck_defaults.py --checks actor-step,time-limit,ks-prune \\
        --seeds 8 --out runs/recheck [--workers 2] [--preset default]

Runs go to ``OUT/<check>/<arm>/...`` and are resumed or skipped when the command is run again
(the sweep's rules), so a study can grow by seeds; each table also goes to
``OUT/<check>.csv``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from sparsepolicy.experiments.config import seed_sequence
from sparsepolicy.experiments.results import (
    COMPARISON_COLUMNS,
    compare,
    comparison_table,
    write_table,
)
from sparsepolicy.experiments.sweep import Job, plan_jobs, run_sweep
from sparsepolicy.experiments.train import default_fine_tuning_episodes, pruned_config

#: runs -> (env, agent, the alternative's config overrides): the default's runs and the
#: alternative's (None: the default's only, the sources of a pruned check).
TRAINED = {
    "actor-step": ("ks", "l0-local-td3", {"td3": {"actor_lr": 3e-4}}),
    "time-limit": ("ks", "l0-poly-td3", {"time_limit": "time-to-go"}),
    "cdr-runs": ("cdr", "l0-poly-td3", None),
}
#: check -> (the runs whose default arm is pruned, terms, alternative selection, default
#: selection): pruned arms.
PRUNED = {
    "ks-prune": ("time-limit", 5, "greedy", "contribution"),
    "cdr-prune": ("cdr-runs", 10, "contribution", "greedy"),
}
#: The checks, each a table.
CHECKS = ("actor-step", "time-limit", "ks-prune", "cdr-prune")


def _train(check, env, agent, overrides, seeds, args, out: Path) -> list[Job]:
    arm = "alternative" if overrides else "default"
    return plan_jobs(env, [agent], seeds, args.preset, out / check / arm, overrides)


def _prune(sources: list[Job], terms: int, selection: str, out: Path) -> list[Job]:
    jobs = []
    for source in sources:
        episodes = default_fine_tuning_episodes(source.config)
        config = pruned_config(source.config, terms, episodes, selection=selection)
        run_dir = out / f"seed-{config.seed}"
        jobs.append(Job(config, str(run_dir), source=source.run_dir, pde=source.pde))
    return jobs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checks", default=",".join(CHECKS))
    parser.add_argument("--seeds", type=int, default=8, help="a count (the paper's 4, then 2, 3..)")
    parser.add_argument("--preset", default="default")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    checks = [c for c in args.checks.split(",") if c]
    unknown = sorted(set(checks) - set(CHECKS))
    if unknown:
        raise SystemExit(f"unknown checks {unknown}; known: {list(CHECKS)}")
    seeds, out = seed_sequence(args.seeds), Path(args.out)
    arms: dict[str, tuple[list[Job], list[Job]]] = {}  # check -> (alternative, default)
    needed = {c for c in checks if c in TRAINED} | {PRUNED[c][0] for c in checks if c in PRUNED}
    for check in sorted(needed):
        env, agent, alternative = TRAINED[check]
        arms[check] = (
            [] if alternative is None else _train(check, env, agent, alternative, seeds, args, out),
            _train(check, env, agent, {}, seeds, args, out),
        )
    run_sweep(
        [job for pair in arms.values() for side in pair for job in side], "local", args.workers
    )
    for check in (c for c in checks if c in PRUNED):
        source, terms, alternative, default = PRUNED[check]
        sources = arms[source][1]
        arms[check] = (
            _prune(sources, terms, alternative, out / check / "alternative"),
            _prune(sources, terms, default, out / check / "default"),
        )
        run_sweep([*arms[check][0], *arms[check][1]], "local", args.workers)
    for check in checks:
        a, b = out / check / "alternative", out / check / "default"
        result = compare(a, b)
        print(
            f"\n{check}: A = the alternative, B = the default (trained on {result.cpus[0]}"
            f" and {result.cpus[1]}); they differ in:"
        )
        for field, value_a, value_b in result.differences:
            print(f"   {field}: {value_a} (A), {value_b} (B)")
        print("\n".join(comparison_table(result.rows)))
        write_table(out / f"{check}.csv", result.rows, COMPARISON_COLUMNS)


if __name__ == "__main__":
    main()
