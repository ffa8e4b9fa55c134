"""Forward+backward time of the L0 polynomial actor: torch library vs. the authors' numpy features.

The authors' actor computes its polynomial features with scikit-learn's ``PolynomialFeatures`` on a
numpy copy of the batch, outside autograd, converts them to torch and feeds them to one gated
linear layer per actuator. The baselines here compute the same features with a numpy loop over
the monomials (this package's column order), then use

- the very same single gated layer as the package (so only the feature path differs), or
- one gated layer per actuator, as the authors' actor does (their model: one gate per
  coefficient; the gates and coefficients are the package's ``HardConcreteGate`` and a column).

All paths are timed in turns within each repeat, so that load from other processes hits them alike.

Run: ``python benchmarks/actor_throughput.py`` (single thread; prints medians and ratios).
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import numpy as np
import torch

from sparsepolicy._threads import set_threads
from sparsepolicy.policies import HardConcreteGate, PolynomialLibrary, SparsePolynomialActor


def numpy_features(x: np.ndarray, factor_columns: list[np.ndarray]) -> np.ndarray:
    """One numpy product per monomial, as a sklearn-style feature map: ``(batch, n_features)``."""
    return np.stack([np.prod(x[:, cols], axis=1) for cols in factor_columns], axis=1)


def timed_in_turns(steps: dict[str, Callable[[], object]], calls: int, repeats: int) -> dict:
    """Seconds per call of each step, one figure per repeat (after a warm-up round)."""
    times: dict[str, list[float]] = {name: [] for name in steps}
    for round_ in range(repeats + 1):
        for name, step in steps.items():
            start = time.perf_counter()
            for _ in range(calls):
                step()
            if round_:
                times[name].append((time.perf_counter() - start) / calls)
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--inputs", type=int, default=9)
    parser.add_argument("--degree", type=int, default=3)
    parser.add_argument("--actions", type=int, default=8)
    parser.add_argument("--calls", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()

    set_threads(1)
    torch.manual_seed(0)
    library = PolynomialLibrary(args.inputs, args.degree)
    actor = SparsePolynomialActor(args.inputs, args.actions, library, sparsity="l0").train()
    dictionary = actor.dictionary
    obs = torch.randn(args.batch, args.inputs)
    # The monomials' factor columns, from the same powers matrix.
    factor_columns = [np.repeat(np.arange(args.inputs), row) for row in library.powers.numpy()]

    def authors_features() -> torch.Tensor:
        return torch.from_numpy(numpy_features(obs.numpy(), factor_columns))

    columns = [dictionary.xi[:, [j]].detach().clone().requires_grad_() for j in range(args.actions)]
    gates = [HardConcreteGate(library.n_features).train() for _ in columns]

    def package_step() -> None:
        actor.zero_grad(set_to_none=True)
        (actor(obs).square().mean() + actor.regularization_loss()).backward()

    def same_layer_step() -> None:
        actor.zero_grad(set_to_none=True)
        action = actor.action_scale * torch.tanh(authors_features() @ dictionary.weight())
        (action.square().mean() + actor.regularization_loss()).backward()

    def per_actuator_step() -> None:
        for p in [*columns, *(g.log_alpha for g in gates)]:
            p.grad = None
        features = authors_features()
        layers = zip(columns, gates, strict=True)
        pre = torch.cat([features @ (xi * g().unsqueeze(1)) for xi, g in layers], dim=1)
        penalty = dictionary.l0_penalty * sum(g.expected_l0() for g in gates)
        (torch.tanh(pre).square().mean() + penalty).backward()

    # Same numbers both ways (same gate sample drawn from the same seed).
    torch.manual_seed(1)
    a = actor(obs)
    torch.manual_seed(1)
    b = torch.tanh(authors_features() @ dictionary.weight())
    assert torch.allclose(a, b, atol=1e-5), "the two feature paths disagree"

    steps = {
        "this package (torch library, one gated layer)": package_step,
        "numpy features + the same gated layer": same_layer_step,
        "numpy features + a gated layer per actuator": per_actuator_step,
        "features only: torch library": lambda: library(obs),
        "features only: numpy loop + from_numpy": authors_features,
    }
    times = timed_in_turns(steps, args.calls, args.repeats)
    medians = {name: statistics.median(t) for name, t in times.items()}
    print(
        f"L0 actor, batch {args.batch}, {args.inputs} inputs, degree {args.degree} "
        f"({library.n_features} features), {args.actions} actions, torch {torch.__version__}, "
        f"1 thread; median of {args.repeats} x {args.calls} calls"
    )
    print(f"{'path':<48}{'median ms':>10}{'min ms':>9}{'vs package':>12}")
    names = list(steps)
    for name in names:
        reference = names[0] if name in names[:3] else names[3]
        print(
            f"{name:<48}{1e3 * medians[name]:>10.3f}{1e3 * min(times[name]):>9.3f}"
            f"{medians[name] / medians[reference]:>11.1f}x"
        )


if __name__ == "__main__":
    main()
