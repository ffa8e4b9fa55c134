"""Where does a 2-D flow's c1 live: in the scales its sensor lattice resolves, or finer?

``c1 = mean(y^2)`` over the grid is, by Parseval, a sum over the state's Fourier modes. For
each policy (the zero action, proportional feedback ``a_i = -tanh(K s_i)``, and the selected
laws of ``--runs``) this runs the protocol's clean test sets of ``--env`` and splits every
step's ``c1`` into the modes a lattice of ``n x n`` sensors resolves without aliasing
(``max(|kx|, |ky|) <= n / 2`` in units of the domain's wavenumber) and the finer ones, then
prints the episode means: what a law of those sensors can see of what it is scored on. Then
the mean ``c1`` over the episodes' first and last quarters (a transient, or where it
stays); the part in the modes that do not vary along ``x`` (``kx = 0``: the streamwise mean,
where Kolmogorov flow's laminar profile lies); the part in the resolved directions that no
sensor reads and no actuator pushes (:func:`hidden_directions`); and the hidden part of the
episodes' starts left to the PDE's linear terms alone (:func:`hidden_floor`).

    python benchmarks/lattice_scales.py [--env kolmogorov-hydrogym] [--gain 1] [--runs DIR ...]
        [--steps N]
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from sparsepolicy._threads import set_threads
from sparsepolicy.envs import make_vec, pde_entry
from sparsepolicy.experiments import preset
from sparsepolicy.experiments.baselines import actuator_sensors, feedback_policy
from sparsepolicy.experiments.evaluate import EVAL_SEED, evaluation_plan, load_run_policy
from sparsepolicy.experiments.rollout import run_episodes


def resolved_modes(pde) -> np.ndarray:
    """``(ny, nx)`` bool: the modes of ``numpy.fft.fft2`` on the grid that the sensor lattice
    (``sqrt(n_sensors)`` per side) resolves without aliasing."""
    per_side = round(np.sqrt(pde.n_sensors))
    ky = np.fft.fftfreq(pde.grid.ny, 1.0 / pde.grid.ny)
    kx = np.fft.fftfreq(pde.grid.nx, 1.0 / pde.grid.nx)
    return np.maximum(np.abs(ky)[:, None], np.abs(kx)[None, :]) <= per_side / 2


def hidden_directions(pde) -> np.ndarray:
    """``(n_points, h)`` orthonormal: the directions among the resolved modes'
    (:func:`resolved_modes`) cosines and sines that no sensor reads and no actuator pushes. A
    law of the lattice can neither see nor move the state there. On an 8 x 8 lattice with a
    torque at each sensor they are the 81 - 64 = 17 directions of the lattice's own Nyquist
    shell that its points do not read; on Kolmogorov flow the laminar vorticity's
    ``cos(4 y)`` lies wholly among them (every torque and sensor sits on one of its zeros),
    and it holds almost all of the hidden part of the zero action's c1."""
    x, y = pde.grid.coordinates
    ky = np.fft.fftfreq(pde.grid.ny, 1.0 / pde.grid.ny)
    kx = np.fft.fftfreq(pde.grid.nx, 1.0 / pde.grid.nx)
    seen = resolved_modes(pde)
    waves = []
    for i, j in zip(*np.nonzero(seen), strict=True):
        if ky[i] < 0 or (ky[i] == 0 and kx[j] < 0):
            continue  # each real mode once: +-k are one cosine and one sine
        phase = 2 * np.pi * (kx[j] * x / pde.grid.length_x + ky[i] * y / pde.grid.length_y)
        waves += [w / np.linalg.norm(w) for w in (np.cos(phase), np.sin(phase)) if w.any()]
    basis = np.stack(waves, axis=1)  # orthonormal on the grid's points
    reads = np.zeros((pde.n_sensors, pde.grid.n_points))
    reads[np.arange(pde.n_sensors), pde.sensor_indices] = 1.0
    _, sizes, vt = np.linalg.svd(np.concatenate([reads, pde.actuators]) @ basis)
    return basis @ vt[int(np.sum(sizes > 1e-9 * sizes.max())) :].T


def hidden_floor(pde, hidden: np.ndarray, starts: np.ndarray, mu: np.ndarray, steps: int) -> float:
    """Mean ``c1`` over ``steps`` control steps of the hidden part (``hidden``: the
    :func:`hidden_directions` of ``pde``) of each episode's start ``starts (B, n_points)`` at
    ``mu (B, P)``, left to the PDE's linear terms alone: what a law that removed the rest at
    once would still be scored, were the nonlinear term to leave that part alone (Kolmogorov
    flow's missing laminar profile, rebuilt by viscosity at the rate ``16 / Re``). A floor
    only where the linear terms damp the hidden directions (not on KS, whose long waves
    grow); every episode is taken to last ``steps``."""
    Y = pde.grid.forward(torch.as_tensor(starts @ hidden @ hidden.T))
    symbol = pde.linear_symbol(torch.as_tensor(mu, dtype=torch.float64))
    c1 = [
        torch.mean(pde.grid.inverse(Y * torch.exp(symbol * n * pde.timeline.control_dt)) ** 2)
        for n in range(steps)
    ]
    return float(torch.stack(c1).mean())


def split_c1(env: str, policy, mu: np.ndarray, steps: int | None) -> dict[str, float]:
    """Mean over the episodes and their steps of ``c1``, the env's own (a check), and its
    parts in the resolved and the finer modes (a step's ``c1`` is its starting state's)."""
    entry = pde_entry(env)
    pde = entry.pde
    vec = make_vec(entry.env_id, len(mu), autoreset_mode="Disabled", max_episode_steps=steps)
    episodes = run_episodes(vec, policy, seed=EVAL_SEED, mu=mu, record=True)
    vec.close()
    alive = np.arange(len(episodes.states) - 1)[:, None] < episodes.steps[None, :]
    y = episodes.states[:-1][alive]  # (alive steps, n_points): each step's starting state
    power = np.abs(np.fft.fft2(y.reshape(-1, pde.grid.ny, pde.grid.nx))) ** 2
    power /= pde.grid.n_points**2  # Parseval: the modes' sum is mean(y^2)
    seen = resolved_modes(pde)
    blind = hidden_directions(pde)
    hidden = y @ blind
    c1 = np.mean(y * y, axis=1)
    quarter = np.arange(len(episodes.states) - 1) * 4 // int(episodes.steps.max())
    step_of = np.broadcast_to(quarter[:, None], alive.shape)[alive]
    return {
        "first quarter": float(c1[step_of == 0].mean()),
        "last quarter": float(c1[step_of == 3].mean()),
        "kx = 0": float(power[:, :, 0].sum() / len(y)),
        "hidden": float(np.sum(hidden * hidden) / pde.grid.n_points / len(y)),
        "floor": hidden_floor(pde, blind, episodes.states[0], mu, int(episodes.steps.max())),
        "env c1": float(np.sum(episodes.c1 * episodes.steps) / episodes.steps.sum()),
        "resolved": float(power[:, seen].sum() / len(y)),
        "finer": float(power[:, ~seen].sum() / len(y)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="kolmogorov-hydrogym")
    parser.add_argument("--gain", type=float, default=1.0, help="the feedback's gain K")
    parser.add_argument("--runs", nargs="*", default=[], help="run directories to score beside")
    parser.add_argument("--steps", type=int, default=None, help="episode length (the protocol's)")
    args = parser.parse_args()
    set_threads(1)
    entry = pde_entry(args.env)
    config = preset("default", entry.name)
    sets = {
        name: mu for name, mu, noise in evaluation_plan(entry.pde.parameters, config) if not noise
    }
    sets.pop("validation", None)
    weights = actuator_sensors(entry.pde)
    policies = {"zero action": lambda obs: np.zeros((len(obs), entry.pde.n_actuators))}
    if weights is not None:
        policies[f"feedback K={args.gain:g}"] = feedback_policy(weights, args.gain)
    for run in args.runs:
        policy, _, run_config = load_run_policy(run, "selected")
        policies[f"{run_config.agent} seed {run_config.seed}"] = policy
    per_side = round(np.sqrt(entry.pde.n_sensors))
    steps = args.steps or config.max_episode_steps or entry.pde.timeline.n_control_steps
    print(
        f"{args.env}: c1 split at the {per_side} x {per_side} lattice's resolution "
        f"(max(|kx|, |ky|) <= {per_side / 2:g}), clean test sets, "
        f"episodes of {steps} control steps"
    )
    print(
        "| policy | set | c1 (env) | c1 | resolved | finer | finer share | first quarter "
        "| last quarter | kx = 0 | hidden | hidden floor |"
    )
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for name, policy in policies.items():
        for set_name, mu in sets.items():
            s = split_c1(entry.name, policy, mu, steps)
            total = s["resolved"] + s["finer"]
            print(
                f"| {name} | {set_name} | {s['env c1']:.4f} | {total:.4f} | {s['resolved']:.4f} "
                f"| {s['finer']:.4f} | {s['finer'] / total:.3f} | {s['first quarter']:.4f} "
                f"| {s['last quarter']:.4f} | {s['kx = 0']:.4f} | {s['hidden']:.4f} "
                f"| {s['floor']:.4f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
