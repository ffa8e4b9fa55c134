"""What one TD3 gradient step costs as KS grows: the shared local law against the per-actuator
polynomial law and the DNN, at 8, 16 and 32 actuators (``ks``, ``ks-44``, ``ks-88``).

The per-actuator law's features grow like the cube of its inputs (``C(n + 3, 3)`` monomials of
``n = Na + 1`` inputs, times ``Na`` actuators); the shared law's do not grow at all (``C(8, 3)
= 56`` on ``mL1, m0, mR1, fc, fs``). Same batch (256), same critics, one torch thread, the
agents timed interleaved in one process; medians of ``--repeats``.

On the 8 x 8 lattice (``ks2d-8x8``, 64 jets) the shared law's window has 9 inputs and 220
monomials, formed for each of 256 x 64 windows; ``PolynomialLibrary.combine`` contracts the
coefficient tensor with ``[1, x]`` instead. The row ``  features (before)`` is the same agent
with the features formed and multiplied (``Library.combine``, the path before), in the same
process, interleaved. The process keeps freed memory, as every command does
(``sparsepolicy.keep_freed_memory``; ``benchmarks/allocator.py`` measures what that saves).

The shared law also runs with the local critic (``td3.critic = "local"``, 64-64: one Q network
for every actuator, which reads ``batch x actuators`` rows), the row ``+ local critic``. A
per-actuator law too large to build on a PDE (``ks-176``) is left out of its rows, said so.

The DNN's rows: ``td3`` with its global critic (one 256-256 Q of the whole state and every
action), ``td3-tuned-local`` (the tuned DNN with the local critic, 64-64) and the same with a
256-256 local critic, the width the choice of 64-64 is measured against.

    python benchmarks/scale_updates.py [--repeats 3] [--steps 20]
        [--pdes ks,ks-44,ks-88,ks2d-8x8]
"""

from __future__ import annotations

import argparse
import statistics
import types

import numpy as np

from sparsepolicy import keep_freed_memory
from sparsepolicy._threads import set_threads
from sparsepolicy.envs import pde_entry
from sparsepolicy.experiments import preset
from sparsepolicy.experiments.build import build_agent
from sparsepolicy.policies import Library
from update_throughput import filled_buffer, rate  # this script's neighbour

BATCH = 256
#: Row label -> (agent, td3 overrides).
AGENTS = {
    "l0-local-td3": ("l0-local-td3", {}),
    "  features (before)": ("l0-local-td3", {}),
    "+ local critic": ("l0-local-td3", {"critic": "local", "critic_hidden": (64, 64)}),
    "l0-poly-td3": ("l0-poly-td3", {}),
    "td3": ("td3", {}),
    "td3-tuned-local": ("td3-tuned-local", {}),
    "  256-256 local critic": ("td3-tuned-local", {"critic_hidden": (256, 256)}),
}


def form_features(agent) -> None:
    """Make the agent's actors form the features and multiply (the path before
    ``PolynomialLibrary.combine``)."""
    for actor in (agent.actor, agent.actor_target):
        library = actor.library
        library.combine = types.MethodType(Library.combine, library)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--pdes", default="ks,ks-44,ks-88,ks2d-8x8")
    args = parser.parse_args()
    set_threads(1)
    keep_freed_memory()
    cases = {}
    for name in args.pdes.split(","):
        pde = pde_entry(name).pde
        buf = filled_buffer(pde.n_sensors + pde.parameters.dim, pde.n_actuators, 4096)
        for label, (agent_name, td3) in AGENTS.items():
            try:
                agent = build_agent(preset("default", name, agent=agent_name, td3=td3), pde)
            except ValueError as err:
                print(f"{name}, {label}: left out ({err})\n")
                continue
            if label == "  features (before)":
                form_features(agent)
            actor_size = sum(p.numel() for p in agent.actor.parameters())
            rng = np.random.default_rng(0)
            cases[(name, label)] = (
                lambda a=agent, b=buf, r=rng: a.update(b.sample(BATCH, r)),
                pde.n_actuators,
                actor_size,
            )
    results = {key: [] for key in cases}
    for _ in range(args.repeats):  # interleaved: machine noise hits every row alike
        for key, (fn, _, _) in cases.items():
            results[key].append(rate(fn, args.steps))
    print(f"TD3 gradient steps at batch {BATCH}, 1 torch thread; median of {args.repeats}\n")
    print(
        f"{'pde':<15}{'actuators':>10}  {'agent':<24}{'actor params':>13}{'ms/update':>11}"
        f"{'x local':>9}"
    )
    for (name, agent_name), values in results.items():
        ms = 1000 / statistics.median(values)
        local = 1000 / statistics.median(results[(name, "l0-local-td3")])
        _, n_act, size = cases[(name, agent_name)]
        print(f"{name:<15}{n_act:>10}  {agent_name:<24}{size:>13,}{ms:>11.2f}{ms / local:>8.1f}x")


if __name__ == "__main__":
    main()
