"""Leading Lyapunov exponent of the uncontrolled PDEs: is the flow chaotic?

Benettin's method (``sparsepolicy.envs.leading_lyapunov_exponent``): a reference trajectory
from the env's warmed-up state and a copy perturbed by ``1e-7`` (mean-free), renormalised every
``--every`` solver steps; the exponent is the mean log growth per time unit after ``--skip``
renormalisations. One row per parameter (the named test points and the training range's
ends), all rows in one batch; ``rms y`` is ``sqrt`` of the mean ``c1`` along the trajectory.

    python benchmarks/lyapunov.py [--pdes ks,ks2d,kolmogorov] [--renormalisations 60]
"""

from __future__ import annotations

import argparse

import numpy as np

from sparsepolicy._threads import set_threads
from sparsepolicy.envs import leading_lyapunov_exponent, pde_entry


def lyapunov(name: str, renormalisations: int, every: int, skip: int) -> list[tuple]:
    """``(mu, exponent, rms of the state)`` per parameter of ``name``."""
    pde = pde_entry(name).make()
    space = pde.parameters
    mus = [space.train_low, space.train_high, *map(np.array, space.test_points.values())]
    chaos = leading_lyapunov_exponent(pde, mus, renormalisations, every, skip)
    # the rms of the state as the mean over renormalisations of sqrt(c1) was, to 1%
    rms = np.sqrt(chaos.c1_mean)
    return [(m, e, r) for m, e, r in zip(mus, chaos.exponent, rms, strict=True)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pdes", default="ks,ks2d,kolmogorov")
    parser.add_argument("--renormalisations", type=int, default=60)
    parser.add_argument("--every", type=int, default=20, help="solver steps between them")
    parser.add_argument("--skip", type=int, default=10, help="first ones left out")
    args = parser.parse_args()
    set_threads(1)
    print(f"{'pde':<12}{'mu':>16}{'exponent (1/time)':>19}{'rms y':>8}")
    for name in args.pdes.split(","):
        for mu, exponent, rms in lyapunov(name, args.renormalisations, args.every, args.skip):
            mu_text = ", ".join(f"{v:g}" for v in mu)
            print(f"{name:<12}{mu_text:>16}{exponent:>19.3f}{rms:>8.2f}")


if __name__ == "__main__":
    main()
