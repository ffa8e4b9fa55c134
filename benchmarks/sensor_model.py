"""A law for a simulator the product can only step: KS as a black box (8 sensors, gymnasium
only), a sensor model identified from 2,000 real control steps, the shared law trained inside
it by gradients, scored on the true task; against TD3's shared law on the same task.

Per seed (1, 7, 92, 256), in one run:

1. **sensor model, degree D** (each of ``--degrees``): ``l0-local-model-apg`` on the black box
   spends ``--steps`` real control steps on a sensor model of its observation (one map shared
   by the sensors, on KS's 3-sensor windows), trains inside it and selects on the model's
   validation episodes;
2. **TD3** (the baseline: what runs on a black box without a model): ``l0-local-td3`` with the
   ``default`` preset on the same task (``--td3-episodes`` to shorten it; 0: leave it out).

Every selected law is scored on the true task's test sets (clean and with sensor noise 0.25).
Real steps count learning and selection on the true task (shared/SPEC.md section 10), as every
run's ``metrics.csv`` does; the test sets are not counted. Prints one row per seed and path,
then the medians.

::

    python benchmarks/sensor_model.py [--seeds 1,7,92,256] [--steps 2000] [--degrees 1,2]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import sparsepolicy
from sparsepolicy._threads import set_threads
from sparsepolicy.experiments.config import preset
from sparsepolicy.experiments.train import train

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples"))
from black_boxes import black_box

from field_model import (  # the same scoring: the selected law on the true test sets
    print_table,
    real_steps_of,
    scores,
)

TASK = "ks-black-box"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", default="1,7,92,256")
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--degrees", default="1,2")
    parser.add_argument("--td3-episodes", type=int, default=200)
    args = parser.parse_args()
    set_threads(1)
    sparsepolicy.register_pde(TASK, black_box("ks"), replace=True)
    seeds = [int(s) for s in args.seeds.split(",")]
    paths = [(f"sensor model, degree {d}", int(d)) for d in args.degrees.split(",")]
    if args.td3_episodes:
        paths.append(("TD3 (l0-local-td3)", None))
    table = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in seeds:
            for name, degree in paths:
                if degree is None:
                    config = preset(
                        "default", TASK, agent="l0-local-td3", seed=seed, episodes=args.td3_episodes
                    )
                else:
                    config = preset(
                        "default",
                        TASK,
                        agent="l0-local-model-apg",
                        seed=seed,
                        model_real_steps=args.steps,
                        model_degree=degree,
                    )
                start = time.perf_counter()
                run = train(config, Path(tmp) / f"{seed}-{degree}")
                wall = time.perf_counter() - start
                table.append((name, seed, real_steps_of(run), {"wall s": wall}, scores(run, TASK)))
                print(f"# {name}, seed {seed}: {wall:.1f} s", flush=True)
    print_table(table)


if __name__ == "__main__":
    main()
