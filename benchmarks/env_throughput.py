"""Environment throughput of every registered PDE: env-steps per second, batched vector env.

Baselines, in the same run: the plain single-environment numpy loop of the authors' KS scheme
(:class:`sparsepolicy.envs.reference.ReferenceKS`, the oracle of the test suite) for KS, and
for every PDE its own vector env with one sub-env (the per-env speed-up of batching).

    python benchmarks/env_throughput.py [--repeats 3] [--sizes 1,16,64,256] [--pdes ks,cdr]
    python benchmarks/env_throughput.py --device cuda --sizes 1024,16384   # on a GPU

Prints a table of medians over ``--repeats``. The ``path`` column says how the PDE is stepped:
``fused`` (the compiled CNAB2 kernel: a polynomial flux and a real symbol), ``torch`` (CNAB2's
or ETDRK4's generic path: a complex symbol, or a flux given as code) or ``exact`` (a linear
PDE). Machines are noisy: compare ratios from one run, not absolute numbers across runs.
"""

from __future__ import annotations

import argparse
import resource
import statistics
import time

import numpy as np
import torch

from sparsepolicy._threads import set_threads
from sparsepolicy.envs import TRANSIENT_CACHE, make_vec, pde_entry, registered_pdes
from sparsepolicy.envs.reference import ReferenceKS
from sparsepolicy.envs.solvers import CNAB2


def solver_path(env) -> str:
    """How the vector env's solver steps its PDE: "fused", "torch" or "exact"."""
    solver = env.control.solver
    if isinstance(solver, CNAB2) and solver._plan is not None:
        return "fused" if not torch.is_complex(env.control.L) else "torch"
    return "exact" if solver.name == "exact" else "torch"


def vector_rate(
    env_id: str, num_envs: int, n_steps: int, threads: int = 1, device: str = "cpu"
) -> float:
    """Env-steps per second of ``n_steps`` batched steps (after reset and warm-up); every
    step returns numpy observations, so a device's work is finished inside the timing."""
    env = make_vec(env_id, num_envs, autoreset_mode="SameStep", num_threads=threads, device=device)
    env.reset(seed=0)
    n_actuators = env.pde.n_actuators
    actions = np.random.default_rng(0).uniform(-1, 1, (num_envs, n_actuators)).astype(np.float32)
    for _ in range(3):
        env.step(actions)
    start = time.perf_counter()
    for _ in range(n_steps):
        env.step(actions)
    return num_envs * n_steps / (time.perf_counter() - start)


def baseline_rate(n_steps: int) -> float:
    """Env-steps per second of the plain numpy single-env KS loop."""
    ref = ReferenceKS(mu=0.1)
    y = ref.initial_state()
    action = np.random.default_rng(0).uniform(-1, 1, 8)
    start = time.perf_counter()
    for _ in range(n_steps):
        y, _ = ref.step(y, action)
    return n_steps / (time.perf_counter() - start)


def rss_mb() -> float:
    """Current resident set size in MB (Linux ``/proc``)."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize() / 2**20


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--sizes", default="1,16,64,256")
    parser.add_argument("--pdes", default=",".join(registered_pdes()))
    parser.add_argument("--device", default="cpu", help="where the envs step (cpu, cuda, mps)")
    args = parser.parse_args()
    set_threads(1)
    sizes = sorted({1, *(int(s) for s in args.sizes.split(","))})
    pdes = [pde_entry(name) for name in args.pdes.split(",")]
    for entry in pdes:  # compile (or load) the kernels outside the timing
        vector_rate(entry.env_id, 64, 2, threads=2, device=args.device)

    base = statistics.median(baseline_rate(200) for _ in range(args.repeats))
    print(f"medians of {args.repeats} repeats; 'threads' = kernel threads (num_threads=)")
    print("x single: against the same PDE's vector env with 1 sub-env; x authors: against the")
    print(f"authors' single-env KS loop (numpy, CPU); envs on {args.device}\n")
    head = f"{'pde':<11}{'path':>6}{'num_envs':>9}{'threads':>8}{'env-steps/s':>14}"
    print(f"{head}{'x single':>10}{'x authors':>11}")
    print(f"{'ks':<11}{'numpy':>6}{1:>9}{1:>8}{base:>14,.0f}{'':>10}{1.0:>11.1f}")
    for entry in pdes:
        env = make_vec(entry.env_id, 1, device=args.device)
        env.reset(seed=0)
        path, n_steps = solver_path(env), entry.pde.timeline.steps_per_action
        cost = n_steps * entry.pde.grid.n_points  # steps that take about as long
        single = None
        for n in sizes:
            for threads in (1, 2) if path == "fused" and n > 32 else (1,):
                steps = max(20, min(300, 2_500_000 // (cost * n)))
                rate = statistics.median(
                    vector_rate(entry.env_id, n, steps, threads, args.device)
                    for _ in range(args.repeats)
                )
                single = rate if n == 1 else single
                authors = f"{rate / base:>11.1f}" if entry.name == "ks" else f"{'':>11}"
                line = f"{entry.name:<11}{path:>6}{n:>9}{threads:>8}{rate:>14,.0f}"
                print(f"{line}{rate / single:>10.1f}{authors}")

    # Memory of a 256-env KS vector env: RSS growth while building and stepping it.
    TRANSIENT_CACHE.clear()
    before = rss_mb()
    env = make_vec(pde_entry("ks").env_id, 256)
    env.reset(seed=0)
    for _ in range(20):
        env.step(np.zeros((256, 8), np.float32))
    print(f"\nRSS growth for a 256-env KS vector env: {rss_mb() - before:.1f} MB")
    print(f"process RSS (torch and numpy included): {rss_mb():.0f} MB")


if __name__ == "__main__":
    main()
