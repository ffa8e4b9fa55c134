"""What glibc's handing freed memory back to the OS costs a training step, and what keeping it
(``sparsepolicy._memory.keep_freed_memory``, which every command calls) saves.

Each repeat runs two fresh processes, one with glibc's default allocator and one with the
freed memory kept, alternately (an allocator is set per process, so not in one). Each times
TD3 gradient steps at batch 256, one torch thread, of:

- ``l0-local-td3`` on ``ks2d-8x8`` (64 jets): the shared law contracted as a coefficient
  tensor (``PolynomialLibrary.combine``), and with its 220 features formed for each of the
  256 x 64 windows (the path before, ``features``);
- the same with the local critic (64-64, one Q network read on 256 x 64 rows), and ``td3``;
- ``l0-local-td3`` on 1-D ``ks`` (8 actuators), whose tensors are small: it should not move.

Medians of ``--repeats`` per row and setting; ``x`` is default over kept.

    python benchmarks/allocator.py [--repeats 3] [--steps 20]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys

#: Row label -> (PDE, agent, td3 overrides, features formed).
ROWS = {
    "ks2d-8x8 l0-local-td3": ("ks2d-8x8", "l0-local-td3", {}, False),
    "ks2d-8x8 l0-local-td3, features": ("ks2d-8x8", "l0-local-td3", {}, True),
    "ks2d-8x8 + local critic": (
        "ks2d-8x8",
        "l0-local-td3",
        {"critic": "local", "critic_hidden": (64, 64)},
        False,
    ),
    "ks2d-8x8 td3": ("ks2d-8x8", "td3", {}, False),
    "ks l0-local-td3": ("ks", "l0-local-td3", {}, False),
}


def child(kept: bool, steps: int) -> dict[str, float]:
    """ms per update of every row, in this process."""
    import numpy as np

    from sparsepolicy._memory import keep_freed_memory
    from sparsepolicy._threads import set_threads

    if kept and not keep_freed_memory():
        raise SystemExit("this C library is not glibc: nothing to compare")
    from scale_updates import BATCH, form_features  # this script's neighbours
    from sparsepolicy.envs import pde_entry
    from sparsepolicy.experiments import preset
    from sparsepolicy.experiments.build import build_agent
    from update_throughput import filled_buffer, rate

    set_threads(1)
    out = {}
    for label, (name, agent_name, td3, features) in ROWS.items():
        pde = pde_entry(name).pde
        buf = filled_buffer(pde.n_sensors + pde.parameters.dim, pde.n_actuators, 4096)
        agent = build_agent(preset("default", name, agent=agent_name, td3=td3), pde)
        if features:
            form_features(agent)
        rng = np.random.default_rng(0)
        out[label] = 1000 / rate(lambda a=agent, b=buf, r=rng: a.update(b.sample(BATCH, r)), steps)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--child", choices=["default", "kept"], help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        print(json.dumps(child(args.child == "kept", args.steps)))
        return
    times: dict[str, dict[str, list[float]]] = {"default": {}, "kept": {}}
    for _ in range(args.repeats):
        for setting in times:
            command = [sys.executable, __file__, "--child", setting, "--steps", str(args.steps)]
            result = subprocess.run(command, capture_output=True, text=True, check=True)
            for label, ms in json.loads(result.stdout.splitlines()[-1]).items():
                times[setting].setdefault(label, []).append(ms)
    print(f"ms per TD3 update at batch 256, 1 torch thread; medians of {args.repeats}\n")
    print(f"{'row':<34}{'default':>9}{'kept':>9}{'x':>7}")
    for label in ROWS:
        default = statistics.median(times["default"][label])
        kept = statistics.median(times["kept"][label])
        print(f"{label:<34}{default:>9.2f}{kept:>9.2f}{default / kept:>6.2f}x")
    before = statistics.median(times["default"]["ks2d-8x8 l0-local-td3, features"])
    now = statistics.median(times["kept"]["ks2d-8x8 l0-local-td3"])
    print(f"\nks2d-8x8 l0-local-td3: features on the default allocator {before:.2f} ms, the")
    print(f"tensor with the memory kept {now:.2f} ms: {before / now:.2f}x")


if __name__ == "__main__":
    main()
