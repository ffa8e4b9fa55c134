"""What a KS law reaches on the protocol's extrapolation set once it has trained there.

The protocol trains on ``|mu| <= 0.2`` and tests extrapolation at ``0.2 < |mu| <= 0.25``
(docs/contract.md). This script trains an agent on a grid that covers the whole range instead
(``-0.25 .. 0.25`` in steps of ``--step``), everything else as the preset says, and scores the
run's selected and final policies on the protocol's own test sets with the standard env (the
same parameters, resets and sensor noise as every other run), and on the extrapolation set's
mirror image ``-mu``. A law that has seen the test parameters is the reference for what any
law learned on the training box can hope to reach there.

    python benchmarks/ks_extrapolation_oracle.py --agent l0-local-td3 --seed 1 --out runs/oracle

prints one row per policy: c1 on interpolation and extrapolation (clean, and with the run's
sensor noise), c1 at each extrapolation parameter, on the mirrored set, and the active terms.
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np

from sparsepolicy._threads import set_threads
from sparsepolicy.envs import KS_PARAMETERS, KuramotoSivashinsky, register_pde
from sparsepolicy.experiments import preset, train
from sparsepolicy.experiments.evaluate import evaluation_sets, load_run_policy, run_policy

PROTOCOL_ENV = "sparsepolicy/KuramotoSivashinsky-v0"


def covering_parameters(step: float):
    """KS's parameter space with a training grid over the whole range ``[-0.25, 0.25]``.

    The admissible range is widened to ``[-0.3, 0.3]`` only so that the run's own periodic
    evaluation keeps an extrapolation set outside its training box; every score this script
    prints is on the protocol's sets.
    """
    if not 0 < step <= 0.25:
        raise ValueError(f"--step must be in (0, 0.25]; got {step}")
    n = round(0.5 / step)
    if not np.isclose(n * step, 0.5):
        raise ValueError(f"--step must divide 0.5 (the range's width); got {step}")
    grid = tuple(float(v) for v in np.round(np.linspace(-0.25, 0.25, n + 1), 6))
    return dataclasses.replace(KS_PARAMETERS, low=(-0.3,), high=(0.3,), grid=(grid,))


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--agent", default="l0-local-td3")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--out", required=True, help="run directory")
    parser.add_argument("--preset", default="default")
    parser.add_argument("--episodes", type=int, default=None)
    parser.add_argument("--step", type=float, default=0.025, help="training grid spacing")
    args = parser.parse_args(argv)
    set_threads(1)  # as every command: extra threads spin (docs/speed.md)
    parameters = covering_parameters(args.step)

    def covering_ks() -> KuramotoSivashinsky:
        pde = KuramotoSivashinsky()  # the same dynamics (and transient cache) as "ks"
        pde.parameters = parameters
        return pde

    register_pde(
        "ks-covering",
        covering_ks,
        env_id="sparsepolicy/KuramotoSivashinsky-Covering-v0",
        replace=True,
    )
    overrides = {"agent": args.agent, "seed": args.seed, "eval_every": 10}
    if args.episodes is not None:
        overrides["episodes"] = args.episodes
    config = preset(args.preset, "ks-covering", **overrides)
    run_dir = train(config, args.out)

    sets = evaluation_sets(KS_PARAMETERS, config.eval_episodes)
    extrapolation = sets["extrapolation"]
    print(f"training grid {parameters.grid[0]}")
    print(f"extrapolation set mu = {np.round(extrapolation[:, 0], 4).tolist()}")
    print("| policy | interpolation | extrapolation | per mu | mirrored | active terms |")
    print("|---|---:|---:|---|---:|---:|")
    rows = []
    for which in ("selected", "final"):
        policy, actor, _ = load_run_policy(run_dir, which)
        clean = {k: run_policy(PROTOCOL_ENV, policy, mu)["c1"] for k, mu in sets.items()}
        noisy = {
            k: float(run_policy(PROTOCOL_ENV, policy, mu, config.eval_noise)["c1"].mean())
            for k, mu in sets.items()
        }
        mirrored = float(run_policy(PROTOCOL_ENV, policy, -extrapolation)["c1"].mean())
        row = {
            "policy": which,
            "interpolation": float(clean["interpolation"].mean()),
            "interpolation_noisy": noisy["interpolation"],
            "extrapolation": float(clean["extrapolation"].mean()),
            "extrapolation_noisy": noisy["extrapolation"],
            "per_mu": clean["extrapolation"].tolist(),
            "mirrored": mirrored,
            "active_terms": int(actor.active_terms().count),
        }
        rows.append(row)
        per_mu = ", ".join(f"{c:.3f}" for c in row["per_mu"])
        print(
            f"| {which} | {row['interpolation']:.3f} ({row['interpolation_noisy']:.3f}) "
            f"| {row['extrapolation']:.3f} ({row['extrapolation_noisy']:.3f}) | {per_mu} "
            f"| {mirrored:.3f} | {row['active_terms']} |"
        )
    return rows


if __name__ == "__main__":
    main()
