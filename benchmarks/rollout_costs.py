"""What the critic-free trainers' rollouts cost: the differentiable control step against the
env's, and the evaluation protocol in one batched env against one env per entry.

1. Milliseconds per KS (or ``--pde``) control step of
   :class:`~sparsepolicy.envs.DifferentiableControl` under a linear tanh law, forward only and
   forward plus the backward of the summed reward, against the vector env's own step (the
   compiled kernel, no gradient) at the same number of episodes.
2. Seconds of :func:`~sparsepolicy.experiments.evaluate.evaluate_policy` (the protocol's plan of
   the ``default`` preset, one batched env) against running each plan entry alone
   (:func:`~sparsepolicy.experiments.run_policy`, as before), for the same law; the rows are
   checked to be the same, bit for bit.

    python benchmarks/rollout_costs.py [--pde ks] [--sizes 18,144] [--repeats 3]

Medians over ``--repeats``, one torch thread. Machines are noisy: compare the ratios of one run.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch

from sparsepolicy._threads import set_threads
from sparsepolicy.envs import DifferentiableControl, make_vec, pde_entry
from sparsepolicy.experiments import preset, run_policy
from sparsepolicy.experiments.evaluate import evaluate_policy, evaluation_plan

STEPS = 10


def step_costs(name: str, n_envs: int) -> tuple[float, float, float]:
    """ms per control step: differentiable forward, forward + backward, the env's step."""
    env = make_vec(pde_entry(name).env_id, n_envs, autoreset_mode="Disabled")
    env.reset(seed=0)
    dynamics = DifferentiableControl(env.pde, env.control.solver)
    terms = dynamics.terms(torch.as_tensor(env.control.mu))
    weights = torch.zeros(env.control.obs_dim, env.pde.n_actuators, requires_grad=True)

    def rollout(backward: bool) -> float:
        start = time.perf_counter()
        state, total = dynamics.state(env.control.Y.clone()), 0.0
        for _ in range(STEPS):
            action = torch.tanh(dynamics.observe(state, terms).float() @ weights)
            result = dynamics.step(state, action, terms)
            state, total = result.state, total + result.reward.mean()
        if backward:
            total.backward()
        return (time.perf_counter() - start) / STEPS * 1e3

    rollout(True)  # caches and first calls
    forward, both = rollout(False), rollout(True)
    zeros = np.zeros((n_envs, env.pde.n_actuators), np.float32)
    start = time.perf_counter()
    for _ in range(STEPS):
        env.step(zeros)
    return forward, both, (time.perf_counter() - start) / STEPS * 1e3


def evaluation_seconds(name: str) -> tuple[float, float]:
    """Seconds of the batched evaluation and of one env per entry, the same rows."""
    config = preset("default", name)
    plan = evaluation_plan(config.pde_entry.pde.parameters, config)
    obs_dim = make_vec(config.pde_entry.env_id, 1).control.obs_dim
    weights = np.random.default_rng(0).normal(0.0, 0.3, (obs_dim, config.pde_entry.pde.n_actuators))

    def policy(obs: np.ndarray) -> np.ndarray:
        return np.tanh(obs @ weights).astype(np.float32)

    start = time.perf_counter()
    rows = evaluate_policy(config.pde_entry.env_id, policy, plan)
    batched = time.perf_counter() - start
    start = time.perf_counter()
    alone = [run_policy(config.pde_entry.env_id, policy, mu, noise) for _, mu, noise in plan]
    separate = time.perf_counter() - start
    if [r["return"] for r in rows] != [float(x) for a in alone for x in a["return"]]:
        raise AssertionError("the batched evaluation's rows differ from the entries' own runs")
    return batched, separate


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pde", default="ks")
    parser.add_argument("--sizes", default="18,144")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    set_threads(1)
    print(f"{args.pde}: ms per control step, median of {args.repeats}")
    print(f"{'episodes':>9}{'diff. forward':>15}{'fwd + bwd':>11}{'env step':>10}{'x env':>8}")
    for n in (int(s) for s in args.sizes.split(",")):
        runs = [step_costs(args.pde, n) for _ in range(args.repeats)]
        forward, both, env = (statistics.median(r[i] for r in runs) for i in range(3))
        print(f"{n:>9}{forward:>15.1f}{both:>11.1f}{env:>10.2f}{both / env:>8.1f}")
    runs = [evaluation_seconds(args.pde) for _ in range(args.repeats)]
    batched, separate = (statistics.median(r[i] for r in runs) for i in range(2))
    print(
        f"\nevaluation protocol (default preset): one batched env {batched:.2f} s, one env per "
        f"entry {separate:.2f} s ({separate / batched:.1f}x), the same rows bit for bit"
    )


if __name__ == "__main__":
    main()
