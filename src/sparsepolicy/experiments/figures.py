"""The paper's figures from a sweep's files (PNG and PDF, each with its data as CSV beside it).

- ``training_curves``: return, c1 and alpha c2 against episodes, mean +- std over seeds, for
  training and for evaluation with and without sensor noise (paper figs. 3 and 5).
- ``space_time``: y(x, t) and u(x, t) under each agent at the named test points (figs. 4, 6);
  with ``agents=()`` the uncontrolled solutions (the example-solution figures).
- ``sparsity``: the learned coefficient pattern (features x actuators) and active terms over
  training.
- ``generalisation``: return against mu across the full parameter range, per agent.
- ``performance_profiles``: the fraction of runs' test episodes at or below each c1, per agent,
  with its bootstrap band (Agarwal et al. 2021).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import matplotlib.ticker
import numpy as np

from sparsepolicy.envs import PDEEntry, make_vec
from sparsepolicy.experiments import confidence
from sparsepolicy.experiments.config import AGENTS, read_run_config, run_label
from sparsepolicy.experiments.evaluate import EVAL_SEED, load_run_policy, run_policy
from sparsepolicy.experiments.results import (
    BASELINE_AGENT,
    REFERENCE_AGENT,
    run_directories,
    write_table,
)
from sparsepolicy.experiments.rollout import run_episodes
from sparsepolicy.experiments.runs import CsvLog

__all__ = [
    "AGENT_COLORS",
    "frontier",
    "generalisation",
    "performance_profiles",
    "space_time",
    "space_time_panel",
    "sparsity",
    "training_curves",
    "transfer",
]

#: One colour per agent, used by every figure: the reproduction's agents fixed, the others
#: from tab20 in registry order.
AGENT_COLORS = {
    "l0-poly-td3": "#d62728",
    "l1-poly-td3": "#ff7f0e",
    "td3": "#1f77b4",
    "td3-tuned": "#2ca02c",
    "td3-no-param": "#7f7f7f",
    BASELINE_AGENT: "#9467bd",
}
_OTHERS = [a for a in AGENTS if a not in AGENT_COLORS]
AGENT_COLORS |= {a: plt.get_cmap("tab20")(i % 20) for i, a in enumerate(_OTHERS)}
METRIC_LABELS = {"return": "episode return", "c1": "mean c1", "alpha_c2": "mean alpha c2"}


def _color(label: str):
    """The colour of an agent, or of the agent a pruned variant (``agent+pruneK``) came from."""
    return AGENT_COLORS.get(label.split("+")[0], "black")


def _line(label: str) -> dict[str, Any]:
    """Line style of an agent: its colour; dashed for a pruned variant (beside its source)."""
    return {"color": _color(label), "linestyle": "--" if "+prune" in label else "-"}


def _save(fig, path: Path) -> list[Path]:
    path.parent.mkdir(parents=True, exist_ok=True)
    outputs = []
    for suffix in (".png", ".pdf"):
        target = path.with_suffix(suffix)
        tmp = target.with_name(f".{target.name}.tmp{suffix}")
        fig.savefig(tmp, dpi=130, bbox_inches="tight")
        tmp.replace(target)
        outputs.append(target)
    plt.close(fig)
    return outputs


def _runs_by_agent(sweep_dir: Path, pde: PDEEntry) -> dict[str, list[Path]]:
    out: dict[str, list[Path]] = {}
    for run in run_directories(sweep_dir):
        config = read_run_config(run)
        if config.env == pde.name:
            out.setdefault(run_label(config), []).append(run)
    return {a: out[a] for a in AGENT_COLORS if a in out} | {
        a: r for a, r in out.items() if a not in AGENT_COLORS
    }


def training_curves(sweep_dir: str | Path, pde: PDEEntry, out: str | Path) -> list[Path]:
    """Fig. 3 / 5: training and evaluation curves, mean +- std over seeds; the last column is
    the validation set that model selection reads."""
    sweep_dir, out = Path(sweep_dir), Path(out)
    runs = _runs_by_agent(sweep_dir, pde)
    panels = [
        ("training", None),
        ("evaluation, clean", "clean"),
        ("evaluation, noisy", "noisy"),
        ("validation (selection)", "validation"),
    ]
    fig, axes = plt.subplots(3, 4, figsize=(17, 8.5), sharex=True, constrained_layout=True)
    data: list[dict[str, Any]] = []
    returns: list[np.ndarray] = []  # the mean return curves, which set the return row's scale
    for agent, dirs in runs.items():
        color = _color(agent)
        for col, (title, noise) in enumerate(panels):
            series = [_curve(d, noise) for d in dirs]
            episodes = sorted(set.intersection(*(set(s) for s in series)))
            for row, metric in enumerate(METRIC_LABELS):
                values = np.array([[s[e][metric] for e in episodes] for s in series])
                mean, std = values.mean(axis=0), values.std(axis=0)
                if metric == "return":
                    returns.append(mean)
                ax = axes[row, col]
                ax.plot(
                    episodes,
                    mean,
                    **_line(agent),
                    marker="o" if len(episodes) < 12 else None,
                    ms=3,
                    label=agent if row == col == 0 else None,
                )
                upper = mean + std if metric != "return" else np.minimum(mean + std, 0.0)
                ax.fill_between(episodes, mean - std, upper, color=color, alpha=0.2, lw=0)
                for e, m, s in zip(episodes, mean, std, strict=True):
                    data.append(
                        {
                            "agent": agent,
                            "panel": title,
                            "metric": metric,
                            "episode": e,
                            "mean": m,
                            "std": s,
                            "n_seeds": len(series),
                        }
                    )
    for col, (title, _) in enumerate(panels):
        axes[0, col].set_title(title)
        axes[2, col].set_xlabel("training episodes")
    for row, label in enumerate(METRIC_LABELS.values()):
        axes[row, 0].set_ylabel(label)
        for ax in axes[row]:
            # costs are positive: log, unless a cost is all zero (a task without c2)
            if row > 0 and any(np.any(line.get_ydata() > 0) for line in ax.get_lines()):
                ax.set_yscale("log")
            ax.grid(alpha=0.3)
    _return_scale(axes[0], returns)
    fig.legend(*axes[0, 0].get_legend_handles_labels(), loc="outside right upper", frameon=False)
    fig.suptitle(f"{pde.name.upper()}: training and evaluation (mean +- std over seeds)")
    write_table(
        out.with_suffix(".csv"),
        data,
        ["agent", "panel", "metric", "episode", "mean", "std", "n_seeds"],
    )
    return _save(fig, out)


def real_steps(sweep_dir: str | Path, pde: PDEEntry, out: str | Path) -> list[Path]:
    """c1 on the test sets (clean) at each evaluation against the real control steps the run
    had taken by then (shared/SPEC.md section 10: learning and selection on the true env),
    log-log, mean +- std over seeds; a run learning inside a model sits at what its model
    cost. Empty where no run logs ``real_steps`` (runs from before it was logged)."""
    sweep_dir, out = Path(sweep_dir), Path(out)
    sets = ("interpolation", "extrapolation")
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True, constrained_layout=True)
    data: list[dict[str, Any]] = []
    for agent, dirs in _runs_by_agent(sweep_dir, pde).items():
        series = [_by_real_steps(d) for d in dirs]
        if not all(series):
            continue
        length = min(len(s) for s in series)  # the evaluations every seed reached
        for ax, name in zip(axes, sets, strict=True):
            steps = np.array([[s[i][0] for i in range(length)] for s in series], float)
            c1 = np.array([[s[i][1][name] for i in range(length)] for s in series])
            x, mean, std = steps.mean(axis=0), c1.mean(axis=0), c1.std(axis=0)
            ax.plot(x, mean, **_line(agent), marker="o", ms=3, label=agent)
            ax.fill_between(
                x, np.maximum(mean - std, 1e-12), mean + std, color=_color(agent), alpha=0.2, lw=0
            )
            data += [
                {
                    "agent": agent,
                    "set": name,
                    "real_steps": a,
                    "mean": m,
                    "std": d,
                    "n_seeds": len(series),
                }
                for a, m, d in zip(x, mean, std, strict=True)
            ]
    if not data:
        plt.close(fig)
        return []
    for ax, name in zip(axes, sets, strict=True):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_title(f"{name}, clean")
        ax.set_xlabel("real control steps (learning and selection)")
        ax.grid(alpha=0.3, which="both")
    axes[0].set_ylabel("mean c1")
    fig.legend(*axes[0].get_legend_handles_labels(), loc="outside right upper", frameon=False)
    fig.suptitle(f"{pde.name.upper()}: c1 against the real control steps (mean +- std over seeds)")
    write_table(
        out.with_suffix(".csv"), data, ["agent", "set", "real_steps", "mean", "std", "n_seeds"]
    )
    return _save(fig, out)


def _by_real_steps(run: Path) -> list[tuple[int, dict[str, float]]]:
    """Per evaluation, in order: the real steps at its episode's metrics row and each test
    set's mean clean c1 (``[]`` when the run does not log ``real_steps``)."""
    steps = {
        int(r["episode"]): r.get("real_steps", "") for r in CsvLog(run / "metrics.csv", []).read()
    }
    groups: dict[int, dict[str, list[float]]] = {}
    for r in CsvLog(run / "eval.csv", []).read():
        if r["set"] != "validation" and float(r["noise"]) == 0:
            groups.setdefault(int(r["episode"]), {}).setdefault(r["set"], []).append(float(r["c1"]))
    out = []
    for episode, sets in sorted(groups.items()):
        if not steps.get(episode):
            return []
        out.append((int(steps[episode]), {k: float(np.mean(v)) for k, v in sets.items()}))
    return out


def _return_scale(axes: Sequence[plt.Axes], means: Sequence[np.ndarray]) -> None:
    """One symlog scale for the return row, fitted to the mean return curves.

    Returns are negative and span decades once an agent diverges: symlog keeps the good
    agents readable next to it. Its linear part ends below the smallest ``|mean|``, so every
    curve is on the log part (none flattened near 0), and the limits are the curves' range
    with a margin: a wide std band is cut at the axis, it no longer sets the scale.
    """
    values = np.concatenate([np.ravel(m) for m in means]) if means else np.zeros(0)
    values = values[np.isfinite(values)]
    sizes = np.abs(values[values != 0])
    linthresh = 10.0 ** np.floor(np.log10(sizes.min())) if sizes.size else 10.0
    for ax in axes:
        ax.set_yscale("symlog", linthresh=linthresh)
        if values.size:
            scale = ax.yaxis.get_transform()  # on the log part, linthresh per decade
            low, high = scale.transform(np.array([values.min(), values.max()]))
            pad = max(0.08 * (high - low), 0.1 * linthresh)
            ax.set_ylim(*scale.inverted().transform(np.array([low - pad, high + pad])))
            _return_ticks(ax, linthresh, (high - low) / linthresh)


def _return_ticks(ax: plt.Axes, linthresh: float, decades: float) -> None:
    """Ticks a reader can read on a return axis spanning ``decades``: within a decade or two a
    decade's one tick is no scale, so also 2 and 5 (every digit within one), in plain numbers."""
    if decades >= 2.5:
        return  # the default decades, as -10^3
    subs = np.arange(1.0, 10.0) if decades < 1 else (1.0, 2.0, 5.0)
    locator = matplotlib.ticker.SymmetricalLogLocator(linthresh=linthresh, base=10, subs=subs)
    ax.yaxis.set_major_locator(locator)
    ax.yaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(lambda v, _: f"{v:g}"))


def _curve(run: Path, panel: str | None) -> dict[int, dict[str, float]]:
    """Per episode, the means of one panel: training (``None``), the test sets ``"clean"`` or
    ``"noisy"``, or the ``"validation"`` set."""
    if panel is None:
        return {
            int(r["episode"]): {k: float(r[k]) for k in METRIC_LABELS}
            for r in CsvLog(run / "metrics.csv", []).read()
        }
    groups: dict[int, list[dict[str, str]]] = {}
    for r in CsvLog(run / "eval.csv", []).read():
        if r["set"] == "validation":
            wanted = panel == "validation"
        else:
            wanted = panel == ("noisy" if float(r["noise"]) > 0 else "clean")
        if wanted:
            groups.setdefault(int(r["episode"]), []).append(r)
    return {
        e: {k: float(np.mean([float(r[k]) for r in rows])) for k in METRIC_LABELS}
        for e, rows in groups.items()
    }


def _rollout(
    pde: PDEEntry, policy, mu: np.ndarray, max_episode_steps: int | None = None
) -> dict[str, np.ndarray]:
    """States ``(T + 1, Nx)`` and actuation ``(T, Nx)`` of one deterministic episode (the
    evaluation's reset seed) of at most ``max_episode_steps`` control steps."""
    vec = make_vec(pde.env_id, 1, autoreset_mode="Disabled", max_episode_steps=max_episode_steps)
    episodes = run_episodes(vec, policy, seed=EVAL_SEED, mu=mu[None], record=True)
    pde, steps = vec.pde, int(episodes.steps[0])
    actions = episodes.actions[:steps, 0].astype(np.float64)
    return {
        "y": episodes.states[: steps + 1, 0],
        "u": (pde.action_scale * actions) @ pde.actuators,
        "c1": float(episodes.c1[0]),
        "alpha_c2": float(episodes.alpha_c2[0]),
    }


def _zero_policy(n_actuators: int):
    """The zero action for a PDE with ``n_actuators``."""

    def zero(obs: np.ndarray) -> np.ndarray:
        return np.zeros((obs.shape[0], n_actuators), np.float32)

    return zero


def space_time_panel(ax, field: np.ndarray, pde, lim: float | None = None):
    """Draw ``field`` ``(T + 1, Nx)`` (a state or actuation from the start of control, one row
    per control step) on ``ax`` as a space-time image: time across, ``x`` up, a diverging map
    symmetric about 0 with ``|field| <= lim`` (default: the field's own largest value).

    Returns:
        The image, for a colour bar.
    """
    tl = pde.timeline
    lim = (float(np.max(np.abs(field))) or 1.0) if lim is None else lim
    t_end = tl.control_start + tl.control_dt * (len(field) - 1)
    return ax.imshow(
        np.asarray(field).T,
        aspect="auto",
        origin="lower",
        cmap="RdBu_r",
        vmin=-lim,
        vmax=lim,
        interpolation="nearest",
        extent=[tl.control_start, t_end, 0, pde.grid.length],
    )


def snapshot_panel(ax, field: np.ndarray, pde, lim: float | None = None):
    """Draw a 2-D PDE's flat ``field`` ``(n_points,)`` on ``ax`` as an image of the domain
    (``x`` across, ``y`` up), the sensors as dots, with a diverging map symmetric about 0 with
    ``|field| <= lim`` (default: the field's own largest value).

    Returns:
        The image, for a colour bar.
    """
    grid = pde.grid
    lim = (float(np.max(np.abs(field))) or 1.0) if lim is None else lim
    image = ax.imshow(
        np.asarray(field).reshape(grid.shape),
        origin="lower",
        cmap="RdBu_r",
        vmin=-lim,
        vmax=lim,
        interpolation="bilinear",
        extent=[0, grid.length_x, 0, grid.length_y],
    )
    x, y = (c[pde.sensor_indices] for c in grid.coordinates)
    ax.plot(x + 0.5 * grid.length_x / grid.nx, y + 0.5 * grid.length_y / grid.ny, "k.", ms=2)
    ax.set_xticks([])
    ax.set_yticks([])
    return image


def colour_limits(
    rows: Sequence[tuple[str, Sequence[np.ndarray]]],
    reference: Sequence[np.ndarray] | None = None,
) -> list[float]:
    """One colour limit per row of panels, ``rows`` being ``(field name, the row's fields)``.

    The states (``"y"``) of every row share one limit, so that a controlled state reads
    against the uncontrolled one on the same scale: the largest ``|y|`` of ``reference`` (the
    uncontrolled states, where the figure shows them; a state beyond it saturates), else of
    all the states. Any other row (an actuation) gets its own largest value; a row of zeros 1.
    """

    def peak(fields: Sequence[np.ndarray]) -> float:
        return max((float(np.max(np.abs(f))) for f in fields), default=0.0)

    states = [f for name, fields in rows if name == "y" for f in fields]
    state = peak(reference) if reference is not None else peak(states)
    limits = [state if name == "y" else peak(fields) for name, fields in rows]
    return [lim or 1.0 for lim in limits]


def field_panel(ax, field: np.ndarray, pde, lim: float | None = None):
    """A field's history ``(T + 1, n_points)`` on ``ax``: space-time in 1-D
    (:func:`space_time_panel`), the last snapshot in 2-D (:func:`snapshot_panel`)."""
    if pde.grid.ndim == 2:
        return snapshot_panel(ax, np.asarray(field)[-1], pde, lim)
    return space_time_panel(ax, field, pde, lim)


def space_time(
    sweep_dir: str | Path | None,
    pde: PDEEntry,
    out: str | Path,
    mus: Sequence[Sequence[float]] | None = None,
    agents: Sequence[str] | None = None,
    max_episode_steps: int | None = None,
) -> list[Path]:
    """Fig. 4 / 6: y(x, t) and u(x, t) per agent (first seed, selected policy) at each
    parameter; for a 2-D PDE the state and the actuation at the episode's end, the
    uncontrolled state beside them. Every state panel is on one colour scale, the uncontrolled
    state's where it is shown (a controlled state beyond it saturates), each actuation row on
    its own, one colour bar per row (:func:`colour_limits`).

    Args:
        sweep_dir: The sweep (``None`` with ``agents=()``: uncontrolled only).
        pde: The PDE's registry entry.
        out: Output path without suffix.
        mus: Parameters (default: the named interpolation and extrapolation points).
        agents: Agents to show (default: all in the sweep); ``()``: the uncontrolled PDE.
        max_episode_steps: The episodes' control steps (default: the PDE's episode); the
            report passes its runs' own.
    """
    entry, pde = pde, pde.pde
    mus = [np.array(m, float) for m in (mus or pde.parameters.test_points.values())]
    runs = _runs_by_agent(Path(sweep_dir), entry) if sweep_dir else {}
    names = list(runs) if agents is None else list(agents)
    policies = {a: load_run_policy(sorted(runs[a])[0], "selected")[0] for a in names}
    if not policies or (pde.grid.ndim == 2 and agents != ()):
        policies = {"uncontrolled": _zero_policy(pde.n_actuators), **policies}
    fields_per_policy = {a: 1 if agents == () or a == "uncontrolled" else 2 for a in policies}
    rows = sum(fields_per_policy.values())
    size = (5.2, 2.3) if pde.grid.ndim == 1 else (3.2, 2.8)
    fig, axes = plt.subplots(
        rows,
        len(mus),
        figsize=(size[0] * len(mus), size[1] * rows),
        squeeze=False,
        constrained_layout=True,
    )
    where = "(x, t)" if pde.grid.ndim == 1 else "(x, y) at the end"
    data = []
    rollouts = {
        agent: [_rollout(entry, policy, mu, max_episode_steps) for mu in mus]
        for agent, policy in policies.items()
    }
    panels = [(a, name) for a in rollouts for name in ["y", "u"][: fields_per_policy[a]]]
    # what a panel shows: the whole history in 1-D, the last snapshot in 2-D (field_panel)
    shown = [
        [r[name][-1] if pde.grid.ndim == 2 else r[name] for r in rollouts[a]] for a, name in panels
    ]
    uncontrolled = [f for (a, _), f in zip(panels, shown, strict=True) if a == "uncontrolled"]
    limits = colour_limits(
        [(name, fields) for (_, name), fields in zip(panels, shown, strict=True)],
        uncontrolled[0] if uncontrolled else None,
    )
    for row, ((agent, label), lim) in enumerate(zip(panels, limits, strict=True)):
        for j, (mu, r) in enumerate(zip(mus, rollouts[agent], strict=True)):
            ax = axes[row, j]
            image = field_panel(ax, r[label], pde, lim)
            ax.set_ylabel(f"{agent}\n{label}{where}" if j == 0 else "")
            mu_text = ", ".join(
                f"{n}={v:.3g}" for n, v in zip(pde.parameters.names, mu, strict=True)
            )
            ax.set_title(f"{mu_text}: c1={r['c1']:.3f}, alpha c2={r['alpha_c2']:.4f}", fontsize=9)
        fig.colorbar(image, ax=list(axes[row]), pad=0.01)
    for j, mu in enumerate(mus):
        for agent, rs in rollouts.items():
            data.append(
                {
                    "agent": agent,
                    "mu": " ".join(f"{v:.6g}" for v in mu),
                    "c1": rs[j]["c1"],
                    "alpha_c2": rs[j]["alpha_c2"],
                }
            )
    for ax in axes[-1]:
        ax.set_xlabel("t" if pde.grid.ndim == 1 else "x")
    write_table(Path(out).with_suffix(".csv"), data, ["agent", "mu", "c1", "alpha_c2"])
    return _save(fig, Path(out))


def sparsity(sweep_dir: str | Path, pde: PDEEntry, out: str | Path) -> list[Path]:
    """The coefficient pattern of the polynomial agents (first seed, selected policy) and the
    active terms over training."""
    runs, actors = {}, {}
    for agent, dirs in _runs_by_agent(Path(sweep_dir), pde).items():
        _, actor, _ = load_run_policy(sorted(dirs)[0], "selected")
        if hasattr(actor, "dictionary"):  # polynomial laws, learned or distilled
            runs[agent], actors[agent] = dirs, actor
    ncols = min(4, len(runs) + 1)
    nrows = -(-(len(runs) + 1) // ncols)
    fig, axes = plt.subplots(
        nrows, ncols, figsize=(4.5 * ncols, 5 * nrows), constrained_layout=True, squeeze=False
    )
    panels, curves = axes.ravel(), axes.ravel()[len(runs)]
    for ax in panels[len(runs) + 1 :]:
        ax.axis("off")
    data = []
    for i, (agent, dirs) in enumerate(runs.items()):
        actor = actors[agent]
        terms = actor.active_terms()
        coef = actor.dictionary.coefficients().detach().numpy()  # exact zeros where pruned
        ax = panels[i]
        lim = float(np.max(np.abs(coef))) or 1.0
        ax.imshow(coef, aspect="auto", cmap="RdBu_r", vmin=-lim, vmax=lim, interpolation="nearest")
        ax.set_title(f"{agent}: {terms.count} active of {coef.size}")
        names = actor.law_names  # a1..a8, or a_i: one law shared by every actuator
        if len(names) <= 16:
            ax.set_xticks(range(len(names)), names)
        ax.set_xlabel("actuator" if len(names) > 1 else "one law for every actuator")
        ax.set_ylabel("feature (library column)")
        for d in dirs:
            metrics = CsvLog(d / "metrics.csv", []).read()
            curves.plot(
                [int(r["episode"]) for r in metrics],
                [int(r["active_terms"]) for r in metrics],
                **_line(agent),
                alpha=0.7,
                label=agent if d == sorted(dirs)[0] else None,
            )
            data += [
                {
                    "agent": agent,
                    "run": d.name,
                    "episode": int(r["episode"]),
                    "active_terms": int(r["active_terms"]),
                }
                for r in metrics
            ]
    curves.set_xlabel("training episodes")
    curves.set_ylabel("active terms")
    if runs:
        curves.legend(frameon=False)
    else:
        curves.text(
            0.5, 0.5, "no polynomial agents in this sweep", ha="center", transform=curves.transAxes
        )
    write_table(Path(out).with_suffix(".csv"), data, ["agent", "run", "episode", "active_terms"])
    return _save(fig, Path(out))


def generalisation(
    sweep_dir: str | Path,
    pde: PDEEntry,
    out: str | Path,
    n: int = 11,
    max_episode_steps: int | None = None,
) -> list[Path]:
    """Return of the selected policies against the parameter across its full range (the first
    parameter varied, the others at the interpolation point, or the training box's centre
    where the space names none), over episodes of at most ``max_episode_steps`` control steps
    (default: the PDE's episode)."""
    space = pde.pde.parameters
    grid = np.linspace(space.low[0], space.high[0], n)
    centre = (space.train_low + space.train_high) / 2
    base = np.array(space.test_points.get("interpolation", centre), float)
    mus = np.tile(base, (n, 1))
    mus[:, 0] = grid
    fig, ax = plt.subplots(figsize=(7, 4), constrained_layout=True)
    data = []
    for agent, dirs in _runs_by_agent(Path(sweep_dir), pde).items():
        returns = np.array(
            [
                run_policy(
                    pde.env_id,
                    load_run_policy(d, "selected")[0],
                    mus,
                    max_episode_steps=max_episode_steps,
                )["return"]
                for d in dirs
            ]
        )
        mean, std = returns.mean(axis=0), returns.std(axis=0)
        color = _color(agent)
        ax.plot(grid, mean, marker="o", **_line(agent), label=agent, ms=3)
        ax.fill_between(grid, mean - std, mean + std, color=color, alpha=0.2, lw=0)
        data += [
            {"agent": agent, "mu": g, "return_mean": m, "return_std": s}
            for g, m, s in zip(grid, mean, std, strict=True)
        ]
    lo, hi = space.train_low[0], space.train_high[0]
    ax.axvspan(lo, hi, color="0.9", zorder=0, label="training range")
    ax.set_xlabel(space.names[0])
    ax.set_ylabel("episode return")
    ax.legend(frameon=False)
    ax.grid(alpha=0.3)
    write_table(Path(out).with_suffix(".csv"), data, ["agent", "mu", "return_mean", "return_std"])
    return _save(fig, Path(out))


def frontier(summary: Sequence[dict[str, Any]], out: str | Path) -> list[Path]:
    """c1 against the terms per actuator of the laws pruned without retraining (solid: clean,
    dashed: noisy), one panel per test set, mean +- std over seeds; fine-tuned pruned runs as
    stars. ``summary`` rows are those of ``report.frontier_summary``."""
    sets = ("interpolation", "extrapolation")
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), constrained_layout=True, sharey=True)
    for ax, set_name in zip(axes, sets, strict=True):
        rows = [r for r in summary if r["set"] == set_name]
        for (agent, noise), group in _by(rows, ("agent", "noise")).items():
            group = sorted(group, key=lambda r: r["terms_per_actuator"])
            x = [r["terms_per_actuator"] for r in group]
            y = np.array([r["c1_mean"] for r in group])
            err = np.array([r["c1_std"] for r in group])
            label = f"{agent}{' (noisy)' if noise else ''}"
            if "+prune" in agent:  # fine-tuned runs: big stars, open when noisy
                face = "none" if noise else _color(agent)
                ax.errorbar(x, y, err, fmt="*", color=_color(agent), ms=12, mfc=face, label=label)
            else:
                fmt = "o-" if noise == 0 else "o--"
                ax.errorbar(x, y, err, fmt=fmt, color=_color(agent), ms=4, label=label)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("active terms per actuator")
        ax.set_title(set_name)
        ax.grid(alpha=0.3, which="both")
    axes[0].set_ylabel("mean c1")
    if summary:
        axes[1].legend(frameon=False, fontsize=7)
    else:
        axes[0].text(0.5, 0.5, "no laws in this sweep", ha="center", transform=axes[0].transAxes)
    columns = ["agent", "kind", "budget", "set", "noise", "terms_per_actuator", "c1_mean", "c1_std"]
    write_table(Path(out).with_suffix(".csv"), summary, columns)
    return _save(fig, Path(out))


def performance_profiles(
    rows: Sequence[dict[str, Any]], out: str | Path, policy: str = "selected"
) -> list[Path]:
    """The fraction of test episodes (all runs of an agent pooled, every entry of the set) whose
    c1 is at or below each threshold, per agent (``policy``'s, the zero action dotted), one
    panel per test set and noise, with the pointwise 95% band of the bootstrap over runs: a
    curve to the upper left is better everywhere, and curves that cross say the mean hides
    something. ``rows`` are result rows (``results.COLUMNS``)."""
    matrices = {
        key: scores
        for key, (_, scores) in confidence.score_matrices(rows).items()
        if key[2] == policy or key[1] == REFERENCE_AGENT
    }
    cells = sorted({(k[3], k[4]) for k in matrices}, key=lambda c: (c[1], c[0] != "interpolation"))
    # clean above noisy, interpolation left of extrapolation
    columns = min(len(cells), 2) or 1
    rows_ = max(-(-len(cells) // columns), 1)
    fig, axes = plt.subplots(
        rows_,
        columns,
        figsize=(5.2 * columns, 3.6 * rows_),
        squeeze=False,
        constrained_layout=True,
        sharex=True,
        sharey=True,
    )
    axes = axes.ravel()
    c1 = np.concatenate([m.ravel() for m in matrices.values()]) if matrices else np.ones(1)
    positive = c1[c1 > 0]
    low = positive.min() if positive.size else 1e-3
    thresholds = np.geomspace(low / 1.5, max(c1.max(), low) * 1.5, 120)
    data = []
    for ax, (set_name, noise) in zip(axes, cells, strict=False):
        for (_, agent, _, s, n), scores in matrices.items():
            if (s, n) != (set_name, noise):
                continue
            fraction, band_low, band_high = confidence.performance_profile(scores, thresholds)
            zero = agent == REFERENCE_AGENT
            style = {"color": "k", "linestyle": ":"} if zero else _line(agent)
            ax.plot(thresholds, fraction, label=f"{agent} ({scores.shape[0]})", **style)
            if not zero:
                ax.fill_between(thresholds, band_low, band_high, color=style["color"], alpha=0.15)
            data += [
                {
                    "agent": agent,
                    "set": s,
                    "noise": n,
                    "runs": scores.shape[0],
                    "c1": t,
                    "fraction": f,
                    "low": lo,
                    "high": hi,
                }
                for t, f, lo, hi in zip(thresholds, fraction, band_low, band_high, strict=True)
            ]
        ax.set_xscale("log")
        ax.set_xlabel("c1 threshold")
        ax.set_title(f"{set_name}, {'noisy' if noise else 'clean'}")
        ax.grid(alpha=0.3, which="both")
    for ax in axes[::columns]:
        ax.set_ylabel("fraction of episodes\nwith c1 <= threshold")
    if cells:
        axes[0].legend(frameon=False, fontsize=7, title="agent (runs)", loc="lower right")
    columns = ["agent", "set", "noise", "runs", "c1", "fraction", "low", "high"]
    write_table(Path(out).with_suffix(".csv"), data, columns)
    return _save(fig, Path(out))


def _by(rows: Sequence[dict[str, Any]], keys: Sequence[str]) -> dict[tuple, list[dict]]:
    out: dict[tuple, list[dict]] = {}
    for r in rows:
        out.setdefault(tuple(r[k] for k in keys), []).append(r)
    return out


def transfer(summary: Sequence[dict[str, Any]], out: str | Path) -> list[Path]:
    """Zero-shot transfer: clean c1 against the number of actuators of the PDE a shared law
    is evaluated on (the one it trained on included), one panel per test set, mean +- std over
    seeds, the zero action of each PDE dashed beside. ``summary`` rows are those of
    ``report.transfer_summary``."""
    sets = ("interpolation", "extrapolation")
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), constrained_layout=True, sharey=True)
    clean = [r for r in summary if r["noise"] == 0]
    for ax, set_name in zip(axes, sets, strict=True):
        rows = [r for r in clean if r["set"] == set_name]
        for (agent,), group in _by(rows, ("agent",)).items():
            group = sorted(group, key=lambda r: r["actuators"])
            x = [r["actuators"] for r in group]
            y, err = [r["c1_mean"] for r in group], [r["c1_std"] for r in group]
            zero = agent == REFERENCE_AGENT
            style = {"color": "k", "linestyle": ":"} if zero else _line(agent)
            style["fmt"] = "s" if zero else "o"
            ax.errorbar(x, y, err, ms=4, label=agent, **style)
        ax.set_xscale("log", base=2)
        ax.set_yscale("log")
        ax.set_xlabel("actuators of the PDE evaluated on")
        ax.set_title(set_name)
        ax.grid(alpha=0.3, which="both")
    axes[0].set_ylabel("mean c1 (clean)")
    axes[1].legend(frameon=False, fontsize=7)
    columns = ["agent", "env", "actuators", "set", "noise", "n_seeds", "c1_mean", "c1_std"]
    write_table(Path(out).with_suffix(".csv"), summary, columns)
    return _save(fig, Path(out))
