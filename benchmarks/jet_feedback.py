"""How wide and how strong should a 2-D PDE's jets be? Proportional feedback decides.

For each jet width (a fraction of the lattice spacing) and amplitude, the feedback
``a = clip(-g m0, -1, 1)`` (each jet against its own sensor, gains ``--gains``) runs one episode
of ``--steps`` control steps at the PDE's interpolation and extrapolation test points, all
rows in one batch; the table gives the zero action's c1 (mean of the state cost over the
episode's second half) and, per width and amplitude, the best gain's, interpolation /
extrapolation. This chose the jets of ``ks2d`` and ``kolmogorov`` (docs/environments.md).

    python benchmarks/jet_feedback.py [--pdes ks2d,kolmogorov] [--steps 100]
"""

from __future__ import annotations

import argparse
import copy

import numpy as np

from sparsepolicy._threads import set_threads
from sparsepolicy.envs import build_control, lattice_layout, pde_entry


def feedback_c1(pde, width: float, amplitude: float, gains: list[float], steps: int) -> np.ndarray:
    """c1 over the second half of an episode, ``(len(gains), 2)``: per gain, interpolation and
    extrapolation, with jets ``width`` of the spacing wide at peak ``amplitude``."""
    pde = copy.copy(pde)
    per_side = round(np.sqrt(pde.n_actuators))
    spacing = pde.grid.nx / per_side
    pde.sensor_indices, pde.actuators = lattice_layout(
        pde.grid, per_side, width * spacing, mean_zero=True
    )
    pde.action_scale = amplitude
    pde.name = f"{pde.name}-jets-{width:g}-{amplitude:g}"  # its own transient cache entries
    points = pde.parameters.test_points
    mus = [np.asarray(points["interpolation"]), np.asarray(points["extrapolation"])]
    n = len(gains) * len(mus)
    control = build_control(pde, n, max_episode_steps=steps)
    rngs = [np.random.default_rng(i) for i in range(n)]
    obs, _ = control.reset(np.arange(n), rngs, [m for _ in gains for m in mus])
    gain = np.repeat(gains, len(mus))[:, None]
    cost = np.zeros(n)
    for k in range(steps):
        action = np.clip(-gain * obs[:, : pde.n_sensors], -1.0, 1.0)
        obs, _, _, _, info = control.step(np.arange(n), action, rngs)
        if k >= steps // 2:
            cost += info["state_cost"]
    return (cost / (steps - steps // 2)).reshape(len(gains), len(mus))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pdes", default="ks2d,kolmogorov")
    parser.add_argument("--widths", default="0.2,0.35,0.5", help="fractions of the spacing")
    parser.add_argument("--amplitudes", default="1,2,4")
    parser.add_argument("--gains", default="0.1,0.3,1")
    parser.add_argument("--steps", type=int, default=100)
    args = parser.parse_args()
    set_threads(1)
    gains = [0.0] + [float(g) for g in args.gains.split(",")]
    for name in args.pdes.split(","):
        pde = pde_entry(name).pde
        print(f"\n{name}: best c1 of a = -g m0 (g in {args.gains}), interpolation / extrapolation")
        print(f"{'width':>7}{'amplitude':>11}{'zero action':>16}{'feedback':>16}{'best g':>8}")
        for width in map(float, args.widths.split(",")):
            for amplitude in map(float, args.amplitudes.split(",")):
                c1 = feedback_c1(pde, width, amplitude, gains, args.steps)
                best = int(np.argmin(c1[1:].sum(axis=1))) + 1
                zero, fed = (f"{r[0]:.2f} / {r[1]:.2f}" for r in (c1[0], c1[best]))
                print(f"{width:>7g}{amplitude:>11g}{zero:>16}{fed:>16}{gains[best]:>8g}")


if __name__ == "__main__":
    main()
