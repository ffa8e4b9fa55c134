"""Kolmogorov flow on HydroGym's configuration: our solver's attractor against HydroGym's.

HydroGym's ``KolmogorovFlow`` (``hydrogym.jax``, v1.0.0): 64 x 64 points on ``[0, 2 pi)^2``,
forcing ``(sin 4y, 0)`` at unit amplitude, ``nu = 1 / Re_H`` with ``Re_H = 200``, a
Runge-Kutta / Crank-Nicolson scheme at ``dt = 1e-3``. Ours (``kolmogorov-hydrogym``) is the
same flow measured in the laminar amplitude ``U_0 = Re_H / 16``: ``Re = (Re_H / 4)^2 = 2500``,
time in ``1 / U_0`` (one of HydroGym's time units is 12.5 of ours). Statistics that do not
depend on the units compare directly: the kinetic energy ``E = <|u|^2> / 2`` and the
dissipation ``D = nu <w^2>`` of the whole flow, each over its laminar value (``U_0^2 / 4``,
``nu n^2 U_0^2 / 2``), their mean and spread along the attractor, and the share of the
enstrophy in the last resolved shell (``|k| >= 16`` of the 21 kept by dealiasing: is 64 x 64
enough at this ``Re``?).

HydroGym is not a dependency (its ``jax`` extra is about 1.3 GB). Give the python of a venv
that has it, and this script runs its half there (that half imports only hydrogym, jax and
numpy)::

    python -m venv /tmp/hg && /tmp/hg/bin/pip install "hydrogym[jax]"
    python benchmarks/kolmogorov_hydrogym.py --hydrogym-python /tmp/hg/bin/python

Without it, the table has our rows only.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

N_FORCING = 4
HYDROGYM_RE = 200.0


def flow_statistics(vorticity: np.ndarray, nu: float, u0: float) -> dict[str, np.ndarray]:
    """Energy and dissipation over their laminar values, and the top shell's enstrophy share,
    of vorticity fields on a periodic ``[0, 2 pi)^2`` grid.

    Args:
        vorticity: The whole flow's vorticity ``(T, n, n)``, any axis order (both are
            periodic with the same length).
        nu: Viscosity in the fields' units.
        u0: The laminar flow's amplitude in the same units.

    Returns:
        ``energy``, ``dissipation`` and ``top_shell``, each ``(T,)``.
    """
    n = vorticity.shape[-1]
    w_hat = np.fft.rfft2(vorticity)
    k0 = np.fft.fftfreq(n, 1.0 / n)[:, None]
    k1 = np.fft.rfftfreq(n, 1.0 / n)[None, :]
    k2 = k0**2 + k1**2
    # |u_hat|^2 = |w_hat|^2 / |k|^2; the rfft's half plane counts its interior columns twice
    weight = np.full(k1.shape, 2.0)
    weight[:, 0] = 1.0
    if n % 2 == 0:
        weight[:, -1] = 1.0
    scale = weight / n**4  # Parseval: mean over points of |f|^2 = sum |f_hat|^2 / n^4
    energy = 0.5 * np.sum(scale * np.abs(w_hat) ** 2 / np.where(k2 > 0, k2, np.inf), axis=(1, 2))
    enstrophy = np.sum(scale * np.abs(w_hat) ** 2, axis=(1, 2))
    top = np.sum((scale * np.abs(w_hat) ** 2) * (k2 >= 16**2), axis=(1, 2))
    return {
        "energy": energy / (u0**2 / 4),
        "dissipation": nu * enstrophy / (nu * N_FORCING**2 * u0**2 / 2),
        "top_shell": top / enstrophy,
    }


def ours(hydrogym_re: float, steps: int, skip: int) -> dict[str, np.ndarray]:
    """Our solver on ``kolmogorov-hydrogym`` at HydroGym's ``Re_H``: one episode (every
    episode starts from the same state), warmed up as the env does (50 of HydroGym's time
    units from its initial state), then ``steps`` control steps uncontrolled; the statistics
    of every control step after the first ``skip``."""
    from sparsepolicy._threads import set_threads
    from sparsepolicy.envs import make_vec, pde_entry, reynolds_from_hydrogym

    set_threads(1)
    entry = pde_entry("kolmogorov-hydrogym")
    reynolds = reynolds_from_hydrogym(hydrogym_re)
    env = make_vec(entry.env_id, 1, mu=[reynolds], max_episode_steps=steps)
    pde = entry.pde
    _, y = pde.grid.coordinates
    laminar = -N_FORCING * np.cos(N_FORCING * y)  # w_L at unit amplitude
    n = pde.grid.nx
    _, info = env.reset(seed=0)
    fields = []
    for step in range(steps):
        _, _, _, _, info = env.step(np.zeros((1, pde.n_actuators), np.float32))
        if step >= skip:
            fields.append(np.asarray(info["state"]) + laminar)
    vorticity = np.stack(fields).reshape(-1, n, n)
    return flow_statistics(vorticity, nu=1.0 / reynolds, u0=1.0)


def hydrogym(hydrogym_re: float, duration: float, skip: float) -> dict[str, np.ndarray]:
    """HydroGym's own solver from its own initial state (vorticity ``cos y - sin x``), uncontrolled
    for ``duration`` of its time units, saved every unit; the first ``skip`` left out."""
    from hydrogym.jax.envs.kolmogorov import FlowConfig, PseudoSpectralNavierStokes2D
    from hydrogym.jax.solvers.base import RungeKuttaCrankNicolson

    flow = FlowConfig(Re=hydrogym_re)
    equation = PseudoSpectralNavierStokes2D(flow)
    solver = RungeKuttaCrankNicolson(flow=flow, dt=1e-3, save_n=1, equation=equation)
    _, saved = solver.solve(dt=1e-3, flow=flow, t_span=(0.0, duration), save_n=1)
    omega_hat = np.asarray(saved)[int(skip) :]
    vorticity = np.fft.irfft2(omega_hat, s=flow.grid_size)
    return flow_statistics(vorticity, nu=1.0 / hydrogym_re, u0=hydrogym_re / N_FORCING**2)


def hydrogym_sources() -> dict[str, list[float]]:
    """What HydroGym's code puts into the vorticity equation for its forcing and for a modal
    action ``sin(k y)`` along ``x``: per term, its projection on the curl of the force it
    names and on ``-(k / 2 pi) sin(k y)``, and the share of its norm left outside both."""
    from hydrogym.jax.envs.kolmogorov import FlowConfig, PseudoSpectralNavierStokes2D

    flow = FlowConfig()
    equation = PseudoSpectralNavierStokes2D(flow)
    _, y = (np.asarray(a) for a in flow.load_mesh(""))
    terms = {"forcing sin(4y)": (4, np.asarray(equation.forcing_term()))}
    for k in (4, 5, 6, 7):
        force = (np.sin(k * y), np.zeros_like(y))
        terms[f"action sin({k}y)"] = (k, np.asarray(equation.control_term(None, force)))
    rows = {}
    for name, (k, source_hat) in terms.items():
        source = np.fft.irfft2(source_hat, s=flow.grid_size)
        basis = np.stack([-k * np.cos(k * y), -(k / (2 * np.pi)) * np.sin(k * y)])
        coefficients, *_ = np.linalg.lstsq(basis.reshape(2, -1).T, source.ravel(), rcond=None)
        left = source.ravel() - coefficients @ basis.reshape(2, -1)
        rows[name] = [
            *map(float, coefficients),
            float(np.linalg.norm(left) / np.linalg.norm(source)),
        ]
    return rows


def summary(stats: dict[str, np.ndarray]) -> dict[str, list[float]]:
    """Mean, standard deviation, 5th and 95th percentile of each statistic, then its means
    over the five fifths of the record (is it stationary?)."""
    return {
        name: [
            float(np.mean(v)),
            float(np.std(v)),
            *map(float, np.percentile(v, [5, 95])),
            *(float(np.mean(part)) for part in np.array_split(v, 5)),
        ]
        for name, v in stats.items()
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--re", type=float, default=HYDROGYM_RE, help="HydroGym's Re")
    parser.add_argument("--steps", type=int, default=10000, help="our control steps (0.25 each)")
    parser.add_argument("--skip-steps", type=int, default=0, help="ours left out")
    parser.add_argument("--duration", type=float, default=300.0, help="HydroGym's time units")
    parser.add_argument("--skip", type=float, default=50.0, help="HydroGym's transient")
    parser.add_argument("--hydrogym-python", help="python of a venv with hydrogym[jax]")
    parser.add_argument("--only-hydrogym", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.only_hydrogym:  # the half that runs in HydroGym's venv: JSON on stdout
        start = time.perf_counter()
        result = summary(hydrogym(args.re, args.duration, args.skip))
        wall = time.perf_counter() - start
        print(json.dumps({**result, "wall_s": wall, "sources": hydrogym_sources()}))
        return
    rows = []
    start = time.perf_counter()
    mine = summary(ours(args.re, args.steps, args.skip_steps))
    span = (args.steps - args.skip_steps) * 0.25 / (args.re / N_FORCING**2)
    rows.append((f"sparsepolicy ({span:.0f} HydroGym units)", mine, time.perf_counter() - start))
    if args.hydrogym_python:
        command = [args.hydrogym_python, __file__, "--only-hydrogym", "--re", str(args.re)]
        command += ["--duration", str(args.duration), "--skip", str(args.skip)]
        # one thread, as ours: XLA's CPU client otherwise spins a pool per core
        single = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
        environment = {**os.environ, "XLA_FLAGS": single}
        done = subprocess.run(command, capture_output=True, text=True, check=False, env=environment)
        if done.returncode:
            sys.exit(f"HydroGym's half failed:\n{done.stderr[-3000:]}")
        theirs = json.loads(done.stdout.strip().splitlines()[-1])
        label = f"HydroGym ({args.duration - args.skip:.0f} units)"
        sources = theirs.pop("sources")
        rows.append((label, theirs, theirs.pop("wall_s")))
    print(f"Kolmogorov flow, n = 4, 64 x 64; Re_H = {args.re:g}, our Re = {(args.re / 4) ** 2:g}")
    print(f"{'solver':<34}{'E / E_lam':>20}{'D / D_lam':>20}{'top-shell Z':>14}{'wall s':>8}")
    for label, stats, wall in rows:
        cells = [f"{stats[k][0]:.3f} +- {stats[k][1]:.3f}" for k in ("energy", "dissipation")]
        top = f"{stats['top_shell'][0]:.1e}"
        print(f"{label:<34}{cells[0]:>20}{cells[1]:>20}{top:>14}{wall:>8.0f}")
    print("(mean +- standard deviation along the attractor; 5th-95th percentiles; the means")
    print(" of the record's fifths, in time order:)")
    for label, stats, _ in rows:
        for k in ("energy", "dissipation"):
            fifths = " ".join(f"{v:.3f}" for v in stats[k][4:])
            print(f"  {label:<34}{k:<12} {stats[k][2]:.3f}-{stats[k][3]:.3f}   {fifths}")
    if args.hydrogym_python:
        print("\nHydroGym's vorticity sources = a (curl of the force) + b (-(k / 2 pi) sin(k y)):")
        print(f"{'term':<20}{'a':>8}{'b':>8}{'outside both':>14}")
        for name, (a, b, left) in sources.items():
            print(f"{name:<20}{a:>8.3f}{b:>8.3f}{left:>14.3f}")


if __name__ == "__main__":
    main()
