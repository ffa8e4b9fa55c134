"""Dyna on KS: TD3's shared law learning on the true PDE with a field model's episodes mixed
into its replay, against TD3's shared law alone (``default``), in real control steps.

Per seed (1, 7, 92, 256), in one run:

1. **Dyna** (``l0-local-dyna-td3``) at each budget of ``--budgets`` (real episodes / model
   rounds, default 16 / 16): the field model from ``model_real_steps`` (2,000) real steps,
   then that many real episodes (the first ``--warmup``, 8, random), each real round
   followed by that many rounds of model episodes into the replay, every episode bringing
   its updates;
2. **TD3** (the baseline): ``l0-local-td3`` with the ``default`` preset, 200 real episodes.

Every selected law is scored on the true KS's validation set (clean: what the budget is
chosen on) and its test sets (clean and with sensor noise 0.25).
Real steps are those the runs log (learning, the model's cost, and the validation episodes of
the evaluations before the last row), plus the last evaluation's validation; the test sets
are not counted. Prints one row per seed and path, then the medians.

::

    python benchmarks/dyna.py [--seeds 1,7,92,256] [--budgets 16/16,24/8] [--td3-episodes 0]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from field_model import print_table, real_steps_of, scores
from sparsepolicy._threads import set_threads
from sparsepolicy.experiments.config import preset
from sparsepolicy.experiments.train import train


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", default="1,7,92,256")
    parser.add_argument("--env", default="ks")
    parser.add_argument("--budgets", default="16/16", help="real episodes / model rounds, ...")
    parser.add_argument("--warmup", type=int, default=8)
    parser.add_argument("--td3-episodes", type=int, default=200, help="0: leave TD3 out")
    args = parser.parse_args()
    set_threads(1)
    paths = {}
    for budget in args.budgets.split(","):
        episodes, ratio = (int(v) for v in budget.split("/"))
        paths[f"Dyna (l0-local-dyna-td3) {episodes} / {ratio}"] = dict(
            agent="l0-local-dyna-td3",
            episodes=episodes,
            warmup_episodes=args.warmup,
            dyna_ratio=ratio,
        )
    if args.td3_episodes:
        paths["TD3 (l0-local-td3)"] = dict(agent="l0-local-td3", episodes=args.td3_episodes)
    table = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in (int(s) for s in args.seeds.split(",")):
            for i, (name, fields) in enumerate(paths.items()):
                config = preset("default", args.env, seed=seed, **fields)
                start = time.perf_counter()
                run = train(config, Path(tmp) / f"{seed}-{i}")
                wall = time.perf_counter() - start
                table.append(
                    (name, seed, real_steps_of(run), {"wall s": wall}, scores(run, args.env))
                )
                print(f"# {name}, seed {seed}: {wall:.1f} s", flush=True)
    print_table(table)


if __name__ == "__main__":
    main()
