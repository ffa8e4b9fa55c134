"""The ``sparsepolicy`` command line."""

from __future__ import annotations

import argparse
import contextlib
import csv
import dataclasses
import functools
import io
import os
import sys
import traceback
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from sparsepolicy._atomic import atomic_write_text

POLICIES = ("zero", "random", "saturate")


def _pde_name(text: str) -> str:
    """``--env``: a registered PDE, ``module:Factory`` (imported and registered here), or a
    saved model's ``model.json`` (or its directory), registered under its absolute path."""
    from sparsepolicy.envs import pde_entry

    if text.endswith(".json") or Path(text).is_dir():
        import sparsepolicy.experiments.identify  # noqa: F401  (its resolver reads model files)

    try:
        return pde_entry(text).name
    except ValueError as err:  # PDEDefinitionError included: the user's factory, named
        if _debug():
            traceback.print_exception(err)
        raise argparse.ArgumentTypeError(str(err)) from err


def _env_flag(parser: argparse.ArgumentParser) -> None:
    from sparsepolicy.envs import registered_pdes

    parser.add_argument(
        "--env",
        type=_pde_name,
        default="ks",
        # your own: docs/custom-pde.md (module:Factory), docs/models.md (a saved model)
        help=f"the PDE: one of {', '.join(registered_pdes())}, module:Factory or a "
        "model.json (default: ks)",
    )


def _preset_flag(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--preset",
        default="default",
        help="smoke (seconds), default (a laptop run), fast (the quickest good law measured), "
        "paper (the authors' budget), or one of the PDE's own (default: default)",
    )


def _parse_mu(text: str | None) -> list[float] | None:
    if text is None:
        return None
    try:
        return [float(v) for v in text.split(",")]
    except ValueError as err:
        raise argparse.ArgumentTypeError(
            f"--mu must be comma-separated numbers; got {text!r}"
        ) from err


def simulate(args: argparse.Namespace) -> int:
    """Run episodes of a fixed policy on the batched env and report the costs."""
    if args.num_envs < 1:
        raise ValueError(f"--num-envs must be >= 1; got {args.num_envs}")
    out = None if args.out is None else _output_directory(args.out)

    from sparsepolicy.envs import make_vec, pde_entry
    from sparsepolicy.experiments.rollout import run_episodes

    entry = pde_entry(args.env)
    env = make_vec(
        entry.env_id,
        args.num_envs,
        mu=args.mu,
        sensor_noise=args.noise,
        autoreset_mode="Disabled",
    )
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(args.seed)
    shape = (args.num_envs, env.pde.n_actuators)

    def policy(obs: np.ndarray) -> np.ndarray:
        if args.policy == "random":
            return rng.uniform(-1, 1, shape).astype(np.float32)
        return np.full(shape, 0.0 if args.policy == "zero" else 1.0, np.float32)

    # a task has no state to draw: its episodes only
    figure = out is not None and not entry.is_task
    episodes = run_episodes(env, policy, seed=args.seed, record=figure)
    pde, n = env.pde, args.num_envs
    steps = int(episodes.steps.max())
    print(f"{args.env}: {n} episode(s) of up to {steps} control steps, policy {args.policy!r}")
    print(f"{'env':>4} {'mu':>24} {'return':>12} {'mean c1':>10} {'mean alpha*c2':>14}")
    for i in range(n):
        mu = ", ".join(f"{m:.4g}" for m in episodes.mu[i])
        print(
            f"{i:>4} {mu:>24} {episodes.returns[i]:>12.3f} {episodes.c1[i]:>10.4f} "
            f"{episodes.alpha_c2[i]:>14.4f}"
        )
    if out is not None:
        text = io.StringIO()
        writer = csv.writer(text, lineterminator="\n")
        writer.writerow(["env", *pde.parameters.names, "return", "mean_c1", "mean_alpha_c2"])
        for i in range(n):
            writer.writerow(
                [i, *episodes.mu[i], episodes.returns[i], episodes.c1[i], episodes.alpha_c2[i]]
            )
        atomic_write_text(out / "episodes.csv", text.getvalue())
        if not figure:
            print(f"wrote {out / 'episodes.csv'}")
            return 0
        first = int(episodes.steps[0])
        _space_time_figure(
            out / "space_time.png",
            pde,
            episodes.states[: first + 1, 0],
            episodes.actions[:first, 0],
            episodes.mu[0],
        )
        print(f"wrote {out / 'episodes.csv'} and {out / 'space_time.png'}")
    return 0


def modes_command(args: argparse.Namespace) -> int:
    """The unstable modes of the PDE at its target state, and whether its layout sees and
    reaches them (:mod:`sparsepolicy.envs.controllability`)."""
    from sparsepolicy.envs import ExternalTask, linear_modes, pde_entry

    pde = pde_entry(args.env).make()
    if isinstance(pde, ExternalTask):
        raise pde.refuse("modes (the linear modes of the solver's step)")
    space = pde.parameters
    if args.mu is not None:
        points = {"--mu": space.validate(args.mu, "--mu")}
    else:
        points = {"training low": space.train_low, "training high": space.train_high}
        points |= {name: np.asarray(mu, dtype=float) for name, mu in space.test_points.items()}
    print(
        f"{args.env}: {pde.n_sensors} sensors, {pde.n_actuators} actuators; the linearisation "
        "at 0, one control step of its solver"
    )
    print(
        f"{'parameter':<15}{'mu':>20}{'unstable':>10}{'unseen':>8}{'unreached':>11}"
        f"{'fastest':>9}{'fastest hidden':>16}"
    )
    blocked = []
    for name, mu in points.items():
        modes = linear_modes(pde, mu)
        rates = modes.growth_rates
        mu_text = ", ".join(f"{v:g}" for v in mu)
        fastest = f"{rates.max():.3f}" if len(rates) else "-"
        hidden = f"{modes.fastest_hidden:.3f}" if modes.hidden.any() else "-"
        print(
            f"{name:<15}{mu_text:>20}{len(rates):>10}{int(modes.unseen.sum()):>8}"
            f"{int(modes.unreached.sum()):>11}{fastest:>9}{hidden:>16}"
        )
        if modes.hidden.any():
            blocked.append(name)
    print("(directions of the state; growth rates per time unit)")
    if modes.bilinear:
        print(
            "bilinear actuation (u y): a law's value at y = 0 changes the linearisation itself, "
            "so this test does not decide (the counts are those at zero action)"
        )
    elif blocked:
        print(
            f"at {', '.join(blocked)}: unstable modes that the sensors cannot see or the "
            "actuators cannot reach; no feedback of these sensors to these actuators, learned "
            "or not, can hold the state at 0 there (docs/environments.md)"
        )
    else:
        print("every unstable mode is seen by a sensor and reached by an actuator")
    return 0


def check_command(args: argparse.Namespace) -> int:
    """``check_pde`` on a PDE (a user's ``module:Factory`` above all), printing each check."""
    from sparsepolicy.envs import check_pde, pde_entry

    entry = pde_entry(args.env)
    print(f"checking {args.env} ({type(entry.pde).__name__})")
    for line in check_pde(entry.make(), max_episode_steps=args.steps):
        print(f"  ok  {line}")
    print(f"{args.env} is ready for training")
    return 0


def _output_directory(path: str, create: bool = False) -> Path:
    """``path`` as a directory that can be written: a clear error before any work if it cannot
    be. Created only with ``create`` (a run creates its own directory once its config is
    valid, so a refused run leaves nothing behind)."""
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} is a file, not a directory")
    existing = next(p for p in (out, *out.parents) if p.exists())
    if not existing.is_dir() or not os.access(existing, os.W_OK):
        raise ValueError(f"--out {out} is not writable ({existing} is not a writable directory)")
    if create:
        out.mkdir(parents=True, exist_ok=True)
    return out


def _space_time_figure(path: Path, pde, states: np.ndarray, actions: np.ndarray, mu) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sparsepolicy.experiments.figures import field_panel

    u = (pde.action_scale * actions) @ pde.actuators
    flat = pde.grid.ndim == 1
    fig, axes = plt.subplots(
        *((2, 1) if flat else (1, 2)),
        figsize=(9, 5) if flat else (9, 4),
        sharex=flat,
        constrained_layout=True,
    )
    where = "(x, t)" if flat else "(x, y) at the end"
    for ax, field, label in ((axes[0], states, "state y"), (axes[1], u, "actuation u")):
        fig.colorbar(field_panel(ax, field, pde), ax=ax)
        ax.set_ylabel("x" if flat else "")
        ax.set_title(label + where)
    axes[-1].set_xlabel("t" if flat else "x")
    names = ", ".join(f"{n} = {v:.4g}" for n, v in zip(pde.parameters.names, mu, strict=True))
    fig.suptitle(f"{pde.name.upper()}: {names}")
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=120)
    plt.close(fig)
    os.replace(tmp, path)


def _boolean(text: str) -> bool:
    value = text.strip().lower()
    if value not in ("true", "false", "1", "0", "yes", "no"):
        raise argparse.ArgumentTypeError(f"expected true or false; got {text!r}")
    return value in ("true", "1", "yes")


def _int_or_word(text: str) -> int | str:
    """An integer, or a word such as ``auto`` (the config checks which words it takes)."""
    try:
        return int(text)
    except ValueError:
        return text


def _flag_type(annotation):
    """The argparse ``type`` of a dataclass field annotation (``"int | None"`` -> int,
    ``"int | str"`` -> an integer or a word, ``"tuple[int, ...]"`` -> comma-separated
    integers)."""
    text = str(getattr(annotation, "__name__", annotation))
    if text.startswith("int | str"):
        return _int_or_word
    if text.startswith("tuple"):
        return _int_list
    return {"int": int, "float": float, "str": str, "bool": _boolean}.get(text.split(" ")[0])


def _int_list(text: str) -> list[int]:
    try:
        return [int(v) for v in text.split(",")]
    except ValueError as err:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated integers; got {text!r}"
        ) from err


#: The config fields whose ``train`` flags have defaults of their own (the run's identity,
#: with ``--preset``): the flags of every other field default to None, "not given".
_IDENTITY_FLAGS = ("env", "agent", "seed")


#: The ``train --help`` metavar of each flag type.
_METAVARS = {
    int: "INT",
    float: "FLOAT",
    str: "TEXT",
    _boolean: "BOOL",
    _int_list: "INT,...",
    _int_or_word: "INT|WORD",
}


@dataclasses.dataclass(frozen=True)
class _ConfigFlag:
    """A ``train`` flag that sets one config field.

    Attributes:
        path: ``(field,)`` for a field of ``TrainConfig``, ``(section, field)`` for one of an
            algorithm's (or pruning's) hyperparameters.
        type: The argparse ``type``.
        help: The help text: the field's sentence and its default.
        group: The ``--help`` group (``FIELD_GROUPS``): the field's, or its section's.
    """

    path: tuple[str, ...]
    type: Callable[[str], Any]
    help: str
    group: str

    @property
    def dest(self) -> str:
        return "_".join(self.path)

    @property
    def flag(self) -> str:
        return "--" + self.dest.replace("_", "-")

    @property
    def metavar(self) -> str:
        return _METAVARS[self.type]

    @classmethod
    def of(cls, f: dataclasses.Field, group: str, section: str | None = None) -> _ConfigFlag:
        """The flag of the field ``f`` of ``TrainConfig``, or of the field ``f`` of the section
        ``section``, in the help group ``group``: its help is ``f``'s ``metadata["help"]`` and
        the default a run gets (:func:`_shown_default`)."""
        path = (f.name,) if section is None else (section, f.name)
        text = f.metadata["help"].removesuffix(".")
        return cls(path, _flag_type(f.type), f"{text} (default: {_shown_default(path)})", group)


@functools.cache
def _config_flags() -> tuple[_ConfigFlag, ...]:
    """The one table of config flags: one per field of ``TrainConfig`` but the identity
    (``--episodes``, ``--degree``, ...), then one per field of each section (``--td3-actor-lr``,
    ``--sac-alpha-lr``, ``--prune-terms``, ...). The parser, the test of which flags were given
    and the overrides all read it."""
    from sparsepolicy.experiments.config import SECTIONS, TrainConfig

    flags = []
    for f in dataclasses.fields(TrainConfig):
        group = f.metadata["group"]
        if f.name in SECTIONS:
            section = dataclasses.fields(SECTIONS[f.name])
            flags += [_ConfigFlag.of(g, group, f.name) for g in section]
        elif f.name not in _IDENTITY_FLAGS:
            flags.append(_ConfigFlag.of(f, group))
    return tuple(flags)


def _flat(values: Any, prefix: tuple[str, ...] = ()) -> dict[tuple[str, ...], Any]:
    """Config fields by path: ``{"td3": {"actor_lr": 1e-3}}`` -> ``{("td3", "actor_lr"):
    1e-3}``."""
    if not isinstance(values, Mapping):
        return {prefix: values}
    flat: dict[tuple[str, ...], Any] = {}
    for key, value in values.items():
        flat |= _flat(value, (*prefix, key))
    return flat


@functools.cache
def _set_by_presets_and_agents() -> tuple[
    frozenset[tuple[str, ...]], dict[tuple[str, ...], dict[str, Any]]
]:
    """The config fields (paths) that some preset of a registered PDE sets, and those that
    agents set (their ``defaults`` and ``overrides``: ``AGENTS``), agent -> value."""
    from sparsepolicy.envs import pde_entry, registered_pdes
    from sparsepolicy.experiments.config import AGENTS
    from sparsepolicy.experiments.presets import pde_presets

    presets = [p for name in registered_pdes() for p in pde_presets(pde_entry(name)).values()]
    by_agent: dict[tuple[str, ...], dict[str, Any]] = {}
    for spec in AGENTS.values():
        for path, value in (_flat(spec.defaults) | _flat({spec.algorithm: spec.overrides})).items():
            by_agent.setdefault(path, {})[spec.name] = value
    return frozenset(path for preset in presets for path in _flat(preset)), by_agent


def _shown_default(path: tuple[str, ...]) -> str:
    """The default of the config field at ``path`` that a run gets, in words: "from --preset"
    where a preset sets it (", --agent" added where agents do too), else its dataclass default
    and the values of the agents that set their own ("0.0005; l0-poly-apg, l0-local-apg:
    0.002"), or that value alone where every agent of the field's algorithm sets it."""
    from sparsepolicy.agents import ALGORITHMS
    from sparsepolicy.experiments.config import AGENTS, SECTIONS, TrainConfig

    preset_paths, by_agent = _set_by_presets_and_agents()
    agents = by_agent.get(path, {})
    if path in preset_paths:
        return "from --preset" + (", --agent" if agents else "")
    owner = SECTIONS[path[0]] if len(path) == 2 else TrainConfig
    shown = {name: _shown(value) for name, value in agents.items()}
    if len(path) == 2 and path[0] in ALGORITHMS and len(set(shown.values())) == 1:
        if set(shown) == {spec.name for spec in AGENTS.values() if spec.algorithm == path[0]}:
            return next(iter(shown.values()))
    text = _shown(owner.__dataclass_fields__[path[-1]].default)
    by_value: dict[str, list[str]] = {}
    for name, value in shown.items():
        by_value.setdefault(value, []).append(name)
    return text + "".join(f"; {', '.join(names)}: {value}" for value, names in by_value.items())


def _shown(value: Any) -> str:
    """A config value as its flag takes it (``true``, ``256,256``, ``0.0003``)."""
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, tuple):
        return ",".join(map(str, value))
    return str(value)


class _HelpAllAction(argparse.Action):
    """``--help-all``: the help with the texts that ``--help`` leaves out (:meth:`hide`)."""

    def __init__(self, option_strings: list[str], dest: str, help: str | None = None) -> None:
        super().__init__(
            option_strings, argparse.SUPPRESS, nargs=0, default=argparse.SUPPRESS, help=help
        )
        self.hidden: list[tuple[Any, str, Any]] = []

    def hide(self, owner: Any, attribute: str) -> None:
        """Leave ``owner.attribute`` (a flag's ``help``, a group's ``description``) out of
        ``--help``: only ``--help-all`` shows it."""
        self.hidden.append((owner, attribute, getattr(owner, attribute)))
        setattr(owner, attribute, argparse.SUPPRESS)

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        for owner, attribute, value in self.hidden:
            setattr(owner, attribute, value)
        parser.print_help()
        parser.exit()


def _config_flags_given(args: argparse.Namespace) -> list[str]:
    """The config flags set on the command line (``--agent``, ``--td3-actor-lr``, ...): those
    whose value is not the ``train`` parser's default (``args.parser``)."""
    flags = {f"--{name}": name for name in (*_IDENTITY_FLAGS, "preset", "config")}
    flags |= {flag.flag: flag.dest for flag in _config_flags()}
    default = args.parser.get_default
    return [flag for flag, dest in flags.items() if getattr(args, dest) != default(dest)]


def _train_config(args: argparse.Namespace):
    """The config of the ``train`` flags: the preset, then ``--config``, then each flag given."""
    from sparsepolicy.experiments.config import TrainConfig, load_config, preset

    base = preset(args.preset, args.env, agent=args.agent, seed=args.seed)
    if args.config:
        base = load_config(args.config, base)
    overrides: dict[str, Any] = {}
    for flag in _config_flags():
        value = getattr(args, flag.dest)
        if value is None:
            continue
        if len(flag.path) == 1:
            overrides[flag.dest] = value
        else:
            section, name = flag.path
            overrides.setdefault(section, {})[name] = value
    return TrainConfig.from_dict(overrides, base)


@contextlib.contextmanager
def _training_progress(config, quiet: bool) -> Iterator[Callable[[dict], None]]:
    """A progress bar over the run's episodes; yields the ``on_round`` callback of ``train``.

    The bar appears with the first round, so a run refused before it starts prints its error
    alone."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    columns = (
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn(
            "{task.completed}/{task.total} ep  return {task.fields[ret]}  c1 {task.fields[c1]}  "
            "c2 {task.fields[c2]}  terms {task.fields[terms]}  {task.fields[rate]} steps/s"
        ),
        TimeElapsedColumn(),
    )
    progress = Progress(*columns, disable=quiet)
    try:
        task = progress.add_task(
            f"{config.agent} on {config.env}",
            total=config.episodes,
            ret="-",
            c1="-",
            c2="-",
            terms="-",
            rate="-",
        )
        steps = [0]

        def on_round(row: dict) -> None:
            if not progress.live.is_started:
                progress.start()
            steps[0] += row["env_steps"]
            progress.update(
                task,
                completed=min(row["episode"], config.episodes),
                ret=f"{row['return']:.1f}",
                c1=f"{row['c1']:.3f}",
                c2=f"{row['alpha_c2'] / 0.1:.3f}",
                terms=row["active_terms"],
                rate=f"{steps[0] / max(row['wall_time'], 1e-9):,.0f}",
            )

        yield on_round
    finally:
        if progress.live.is_started:
            progress.stop()


def train_command(args: argparse.Namespace) -> int:
    """Train one agent (or resume a run), with a progress display."""
    from sparsepolicy.experiments.config import read_run_config
    from sparsepolicy.experiments.train import train

    if args.resume:
        given = _config_flags_given(args)
        if given:
            raise ValueError(
                f"--resume continues the run with its own config; drop {', '.join(given)} "
                "(to change a run, train a new one with --out)"
            )
        run_dir = Path(args.resume)
        config = read_run_config(run_dir)
    else:
        if not args.out:
            raise ValueError("--out DIR is required (or --resume DIR)")
        config, run_dir = _train_config(args), _output_directory(args.out)
    with _training_progress(config, args.quiet) as on_round:
        train(
            config,
            run_dir,
            resume=bool(args.resume),
            on_round=on_round,
            overwrite=args.overwrite,
            strict_provenance=args.strict_provenance,
        )
    print(f"run written to {run_dir}")
    return 0


def prune_command(args: argparse.Namespace) -> int:
    """Prune a finished run to a term budget and fine-tune it into a new run directory."""
    from sparsepolicy.experiments.config import read_run_config
    from sparsepolicy.experiments.train import (
        default_fine_tuning_episodes,
        prune_run,
        pruned_config,
    )

    source = read_run_config(args.run_dir)
    episodes = args.episodes
    if episodes is None:
        episodes = default_fine_tuning_episodes(source)
    target = pruned_config(source, args.terms, episodes, args.per, args.selection, args.steps)
    run_dir = _output_directory(args.out)
    with _training_progress(target, args.quiet) as on_round:
        prune_run(
            args.run_dir,
            run_dir,
            args.terms,
            episodes,
            per=args.per,
            selection=args.selection,
            steps=args.steps,
            resume=args.resume,
            overwrite=args.overwrite,
            on_round=on_round,
        )
    print(f"pruned run written to {run_dir}")
    return 0


def compare_command(args: argparse.Namespace) -> int:
    """Do the runs of one directory beat those of another? Intervals and the verdict per set."""
    from sparsepolicy.experiments.results import (
        COMPARISON_COLUMNS,
        FIXED_AGENTS,
        compare,
        comparison_table,
        write_table,
    )

    result = compare(args.a, args.b, args.policy)
    for name, path, (env, agent, seeds), cpus in zip(
        "AB", (args.a, args.b), result.sides, result.cpus, strict=True
    ):
        runs = f"{len(seeds)} runs (seeds {_ints(seeds)})" if seeds else "one law, no seeds"
        trained = f", trained on {cpus}" if cpus else ""
        print(f"{name}: {path}: {agent} on {env}, {runs}{trained}")
    for field, a, b in result.differences:  # none against a fixed law: it has no config
        print(f"   {field}: {a} (A), {b} (B)")
    if not result.differences and args.b not in FIXED_AGENTS:
        print("   the runs' configs differ in nothing but their seeds")
    print(f"\n{args.policy} policies, c1: mean [95% interval], IQM; P(A beats B) [95% interval]")
    print("\n".join(comparison_table(result.rows)))
    print(
        "A beats B: a run of A ends an entry with a lower c1 than a run of B; yes when the "
        "interval lies above 0.5, no when below, else undecided"
    )
    if args.csv:
        write_table(args.csv, result.rows, COMPARISON_COLUMNS)
    return 0


def _ints(values: list[int]) -> str:
    return ", ".join(map(str, values))


@contextlib.contextmanager
def _evaluation_progress(config, env: str, which: str, quiet: bool) -> Iterator[Callable]:
    """A progress display over the control steps of an evaluation of a run of ``config`` on
    ``env`` (every entry of its sets steps in one batch); yields the ``on_step`` callback of
    ``evaluate_run``."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from sparsepolicy.envs import pde_entry

    steps = config.max_episode_steps or pde_entry(env).episode_steps
    columns = (TextColumn("[bold]{task.description}"), BarColumn(), TimeElapsedColumn())
    with Progress(*columns, disable=quiet, transient=True) as progress:
        task = progress.add_task(f"evaluating the {which} policy on {env}", total=steps)
        yield lambda step: progress.advance(task)


def evaluate_command(args: argparse.Namespace) -> int:
    """Evaluate a run's final and selected actors on the validation and test sets."""
    from sparsepolicy.experiments.config import read_run_config
    from sparsepolicy.experiments.evaluate import evaluate_run, same_actors

    config = read_run_config(args.run_dir)
    if args.env is not None and args.env != config.env:
        print(f"trained on {config.env}, evaluated zero-shot on {args.env}")
    # the actors to evaluate -> how the tables name them
    if args.policy != "both":
        labels = {args.policy: args.policy}
    elif same_actors(args.run_dir):
        print("the selected actor is the final one (its last evaluation was its best)")
        labels = {"final": "final and selected"}
    else:
        labels = {"final": "final", "selected": "selected"}
    for policy, which in labels.items():
        with _evaluation_progress(config, args.env or config.env, which, args.quiet) as on_step:
            rows = evaluate_run(args.run_dir, args.n, policy, args.mu, args.env, on_step)
        if args.mu is not None:  # each parameter on its own row, then the mean
            print(f"{which} policy")
            print(f"{'mu':<24}{'noise':>6}{'return':>12}{'c1':>10}{'alpha*c2':>10}")
            for r in rows:
                print(
                    f"{r['mu']:<24}{r['noise']:>6}{r['return']:>12.2f}{r['c1']:>10.4f}"
                    f"{r['alpha_c2']:>10.4f}"
                )
        print(f"{which} policy (means over parameters)")
        print(f"{'set':<14}{'noise':>6}{'return':>12}{'c1':>10}{'alpha*c2':>10}")
        groups = dict.fromkeys((r["set"], r["noise"]) for r in rows)
        for set_name, noise in groups:
            sel = [r for r in rows if r["set"] == set_name and r["noise"] == noise]
            mean = {k: np.mean([r[k] for r in sel]) for k in ("return", "c1", "alpha_c2")}
            print(
                f"{set_name:<14}{noise:>6}{mean['return']:>12.2f}{mean['c1']:>10.4f}"
                f"{mean['alpha_c2']:>10.4f}"
            )
    return 0


def equations_command(args: argparse.Namespace) -> int:
    """Print a run's learned control laws."""
    from sparsepolicy.experiments.evaluate import load_run_policy

    _, actor, config = load_run_policy(args.run_dir, args.policy)
    if not hasattr(actor, "equations"):
        raise ValueError(f"the {config.agent} agent is a neural network: it has no equations")
    if args.card:
        from sparsepolicy.experiments.laws import run_law_cards

        cards = run_law_cards(args.run_dir, args.policy, args.precision)
        print("\n\n".join(card.markdown(args.precision) for card in cards))
        return 0
    from sparsepolicy.experiments.laws import law_equations

    equations = law_equations(actor, config.pde_entry.pde, args.precision, args.observed)
    collapsed = not args.as_learned
    print(equations.latex(collapsed) if args.latex else equations.text(collapsed))
    return 0


def _sweep_plan(args: argparse.Namespace) -> tuple[list[str], list[int], dict]:
    """Agents, seeds and config overrides of the ``sweep`` / ``reproduce`` flags."""
    from sparsepolicy.experiments.config import REPRODUCE_AGENTS, preset_agent, seed_sequence

    if args.agents is None:
        own = preset_agent(args.preset, args.env)
        agents = [own] if own else list(REPRODUCE_AGENTS)
    else:
        agents = [a for a in args.agents.split(",") if a]
    try:
        seeds = [int(s) for s in args.seeds.split(",") if s]
    except ValueError as err:
        raise ValueError(
            f"--seeds must be a count or comma-separated integers; got {args.seeds!r}"
        ) from err
    if "," not in args.seeds:  # a count: the paper's seeds, then 2, 3, 4, ...
        seeds = seed_sequence(seeds[0]) if seeds else seeds
    overrides = {"episodes": args.episodes} if args.episodes is not None else {}
    if args.time_limit is not None:
        overrides["time_limit"] = args.time_limit
    return agents, seeds, overrides


@contextlib.contextmanager
def _job_progress(label: str, total: int, quiet: bool):
    """A progress bar across jobs; yields ``(on_result, on_report_step)``: the callback that
    advances it, and ``reproduce``'s callback for a second bar over the report's steps
    (``report.REPORT_STEPS``), shown from its first step."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from sparsepolicy.experiments.report import REPORT_STEPS

    columns = (
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("{task.fields[detail]}"),
        TimeElapsedColumn(),
    )
    with Progress(*columns, disable=quiet) as progress:
        task = progress.add_task(label, total=total, detail=f"0/{total} runs")
        steps: list = []

        def on_result(result) -> None:
            progress.advance(task)
            done = int(progress.tasks[task].completed)
            detail = f"{done}/{total} runs  {result.name}: {result.status}"
            progress.update(task, detail=detail)

        def on_report_step(name: str) -> None:
            if steps:
                progress.advance(steps[0])
            else:
                steps.append(progress.add_task("report", total=len(REPORT_STEPS), detail=""))
            progress.update(steps[0], detail=name)

        yield on_result, on_report_step
        if steps:
            progress.update(steps[0], completed=len(REPORT_STEPS), detail="written")


def sweep_command(args: argparse.Namespace) -> int:
    """Run every agent x seed on a backend; report each job; non-zero exit if any failed."""
    from sparsepolicy.experiments.sweep import plan_jobs, run_sweep

    agents, seeds, overrides = _sweep_plan(args)
    jobs = plan_jobs(args.env, agents, seeds, args.preset, args.out, overrides)
    with _job_progress("sweep", len(jobs), args.quiet) as (on_result, _):
        results = run_sweep(jobs, args.backend, args.workers, args.address, on_result)
    for r in results:
        print(f"{r.status:>8}  {r.name:<36} {r.wall_time:8.1f} s  {r.run_dir}")
        if r.error:
            print("          " + r.error.splitlines()[0])
    failed = [r for r in results if r.status == "failed"]
    print(f"{len(results) - len(failed)} of {len(results)} jobs finished; {len(failed)} failed")
    return 1 if failed else 0


def reproduce_command(args: argparse.Namespace) -> int:
    """Sweep + evaluation + figures + report; the main job."""
    from sparsepolicy.envs import pde_entry
    from sparsepolicy.experiments.config import AGENTS, agent_spec
    from sparsepolicy.experiments.presets import pde_auto
    from sparsepolicy.experiments.report import reproduce

    agents, seeds, overrides = _sweep_plan(args)
    default_prune = pde_auto(pde_entry(args.env))["reproduce_prune_terms"]
    prune = default_prune if args.prune is None else args.prune
    kinds = [AGENTS.get(agent_spec(a)[0]) for a in agents]  # unknown ones: refused by the plan
    polynomial = [k for k in kinds if k is not None and k.has_law]
    transfer = [pde_entry(e).name for e in (args.transfer or "").split(",") if e]
    if transfer and not any(k is not None and k.shared_law for k in kinds):
        raise ValueError(
            "--transfer evaluates shared laws on other PDEs: add a shared-law agent to --agents "
            "(l0-local-td3, l1-local-td3, ...)"
        )
    jobs = (len(agents) + (len(polynomial) if prune else 0)) * len(seeds)
    with _job_progress("reproduce", jobs, args.quiet) as (on_result, on_report_step):
        report = reproduce(
            args.env,
            args.preset,
            args.out,
            agents,
            seeds,
            args.backend,
            args.workers,
            args.address,
            overrides,
            on_result,
            prune_terms=prune,
            transfer=transfer,
            overwrite=args.overwrite,
            on_report_step=on_report_step,
        )
    print(f"report: {report} (and {report.with_suffix('.html')})")
    return 0


def _sweep_flags(parser: argparse.ArgumentParser, out_help: str, out_required: bool) -> None:
    """The flags ``sweep`` and ``reproduce`` share."""
    from sparsepolicy.experiments.config import REPRODUCE_AGENTS, SEEDS, TIME_LIMITS
    from sparsepolicy.experiments.sweep import BACKENDS

    _env_flag(parser)
    parser.add_argument(
        "--agents",
        default=None,
        help="comma-separated agents, AGENT@PRESET for one under its own preset (e.g. "
        "l0-local-apg@fast beside default TD3 runs) (default: the preset's agent where it "
        f"names one, as fast does, else the paper's four and td3-tuned: "
        f"{','.join(REPRODUCE_AGENTS)})",
    )
    parser.add_argument(
        "--seeds",
        default=",".join(map(str, SEEDS)),
        help="a count N (the paper's seeds 1,7,92,256, then 2,3,4,5,6,8,...: --seeds 8) or "
        "comma-separated seeds (one seed: '7,')",
    )
    _preset_flag(parser)
    parser.add_argument("--episodes", type=int, default=None, help="override the preset's budget")
    parser.add_argument(
        "--time-limit",
        choices=("auto", *TIME_LIMITS),
        default=None,
        help="how the learner treats the time limit (default: the preset's, 'auto')",
    )
    parser.add_argument("--out", required=out_required, default=None, help=out_help)
    parser.add_argument("--backend", choices=BACKENDS, default="local")
    parser.add_argument("--workers", type=int, default=2, help="parallel runs (local backend)")
    parser.add_argument("--address", default=None, help="Ray cluster address (ray backend)")
    parser.add_argument("--quiet", action="store_true", help="no progress display")


class _Parser(argparse.ArgumentParser):
    """argparse, with the error and a pointer to ``--help`` instead of the whole usage (the
    ``train`` usage alone is dozens of lines, burying the one that says what is wrong)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message}\n(see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="sparsepolicy",
        description="Sparse, interpretable control laws for parametric PDEs.",
    )
    common = _Parser(add_help=False)  # every command's flags: --debug, --threads
    common.add_argument(
        "--debug",
        action="store_true",
        help="show a traceback instead of a message for an error (or SPARSEPOLICY_DEBUG=1)",
    )
    common.add_argument(
        "--threads",
        type=int,
        default=None,
        help="torch threads of this process (default: OMP_NUM_THREADS if set, else 1: extra "
        "threads spin while they wait and slow every command on a busy machine)",
    )
    common.add_argument(
        "--env-workers",
        type=int,
        default=None,
        metavar="N",
        help="processes that step an external task's envs, 0: none; results do not change "
        "(default: SPARSEPOLICY_ENV_WORKERS, else the task's)",
    )
    commands = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    _train_parser(commands, common)
    _sweep_parsers(commands, common)
    _evaluate_parser(commands, common)
    _equations_parser(commands, common)
    _prune_parser(commands, common)
    _compare_parser(commands, common)
    _simulate_parser(commands, common)
    _identify_parser(commands, common)
    _modes_parser(commands, common)
    _check_parser(commands, common)
    return parser


def _agent_help() -> str:
    """``train --agent``'s help: every agent of ``AGENTS``, the sparse laws by name pattern."""
    from sparsepolicy.agents import ALGORITHMS
    from sparsepolicy.experiments.config import AGENTS, DICTIONARY_ACTORS, TrainConfig

    laws: dict[str, list[str]] = {}  # sparsities -> the algorithms with sparse laws of them
    for algorithm in ALGORITHMS:
        sparsities = [s.sparsity for s in AGENTS.values() if s.algorithm == algorithm and s.has_law]
        laws.setdefault("/".join(dict.fromkeys(sparsities)), []).append(algorithm)
    actors = "/".join(DICTIONARY_ACTORS)
    patterns = "; ".join(f"{sparsity}-{actors}-{'/'.join(algs)}" for sparsity, algs in laws.items())
    return (
        f"{', '.join(name for name, spec in AGENTS.items() if not spec.has_law)}, or a sparse "
        f"law: {patterns} (poly: one per actuator, local: one shared by them) "
        f"(default: from --preset, else {TrainConfig.agent})"
    )


def _train_parser(commands, common: argparse.ArgumentParser) -> None:
    """``train``: the run's flags, then one per config field (:func:`_config_flags`), in the
    groups of ``FIELD_GROUPS``; the algorithms' groups only under ``--help-all``."""
    from sparsepolicy.agents import ALGORITHMS
    from sparsepolicy.experiments.config import AGENTS, FIELD_GROUPS, SECTIONS, TrainConfig

    fields = {f.name: f for f in dataclasses.fields(TrainConfig)}
    hidden = [fields[name].metadata["group"] for name in ALGORITHMS]
    tr = commands.add_parser(
        "train",
        help="train one agent (any algorithm) on a PDE",
        parents=[common],
        usage="%(prog)s (--out DIR | --resume DIR) [options]",
        description="Train one agent on a PDE (or continue a run: --resume). --help-all "
        f"shows the flags of each algorithm ({', '.join(hidden)}) too.",
        formatter_class=functools.partial(argparse.HelpFormatter, max_help_position=30),
    )
    help_all = tr.add_argument(
        "--help-all",
        action=_HelpAllAction,
        help="show this help with every algorithm's flags too",
    )
    _preset_flag(tr)
    tr.add_argument("--config", default=None, help="YAML/TOML/JSON file of config fields")
    tr.add_argument("--quiet", action="store_true", help="no progress display")
    groups = {title: tr.add_argument_group(title) for title in FIELD_GROUPS}
    for name in SECTIONS:
        groups[fields[name].metadata["group"]].description = fields[name].metadata["help"]
    _env_flag(groups[fields["env"].metadata["group"]])
    agent = groups[fields["agent"].metadata["group"]]
    agent.add_argument(
        "--agent", choices=sorted(AGENTS), default=None, metavar="AGENT", help=_agent_help()
    )
    seed = fields["seed"]
    groups[seed.metadata["group"]].add_argument(
        "--seed",
        type=int,
        default=seed.default,
        metavar="INT",
        help=f"{seed.metadata['help'].removesuffix('.')} (default: {seed.default})",
    )
    output = groups[fields["checkpoint_every"].metadata["group"]]
    output.add_argument("--out", default=None, metavar="DIR", help="directory to write the run to")
    output.add_argument("--resume", default=None, metavar="DIR", help="continue the run in DIR")
    output.add_argument(
        "--overwrite", action="store_true", help="replace another (or a finished) run in --out"
    )
    output.add_argument(
        "--strict-provenance",
        action="store_true",
        help="with --resume: refuse a run begun by other code (default: warn)",
    )
    for flag in _config_flags():
        action = groups[flag.group].add_argument(
            flag.flag,
            dest=flag.dest,
            type=flag.type,
            default=None,
            metavar=flag.metavar,
            help=flag.help,
        )
        if flag.group in hidden:
            help_all.hide(action, "help")
    for title in hidden:
        help_all.hide(groups[title], "description")
    # the parser rides along: --resume tells the flags given from its defaults
    tr.set_defaults(run=train_command, parser=tr)


def _sweep_parsers(commands, common: argparse.ArgumentParser) -> None:
    sw = commands.add_parser(
        "sweep", help="train every agent x seed (local processes or Ray)", parents=[common]
    )
    _sweep_flags(sw, "sweep directory (<out>/<env>/<agent>/seed-S)", out_required=True)
    sw.set_defaults(run=sweep_command)

    rp = commands.add_parser(
        "reproduce", help="sweep + evaluation + figures + report", parents=[common]
    )
    _sweep_flags(rp, "output directory (default runs/reproduce-ENV-PRESET)", out_required=False)
    rp.add_argument(
        "--overwrite",
        action="store_true",
        help="replace another study that --out holds (its runs, figures and report)",
    )
    rp.add_argument(
        "--prune",
        type=int,
        default=None,
        metavar="K",
        help="prune every polynomial run to K terms per actuator and fine-tune it for a "
        "quarter of its episodes, reported as <agent>+pruneK (default: ks 5, cdr 10; 0: none)",
    )
    rp.add_argument(
        "--transfer",
        default=None,
        metavar="ENVS",
        help="also evaluate every shared-law run zero-shot on these comma-separated PDEs of "
        "its family (e.g. ks-44,ks-88,ks-176): transfer.csv, a figure and a report section",
    )
    rp.set_defaults(run=reproduce_command)


def _evaluate_parser(commands, common: argparse.ArgumentParser) -> None:
    ev = commands.add_parser(
        "evaluate", help="evaluate a run's actors (docs/contract.md)", parents=[common]
    )
    ev.add_argument("run_dir")
    ev.add_argument("--n", type=int, default=None, help="parameters per test set")
    ev.add_argument(
        "--policy",
        choices=("both", "final", "selected"),
        default="both",
        help="the final actor, the one selected on the validation set, or both",
    )
    ev.add_argument(
        "--mu",
        type=_parse_mu,
        action="append",
        default=None,
        help="evaluate at this parameter instead of the protocol's sets (KS: mu; CDR: "
        "nu,c,r; repeat for several; --mu=-0.2 for a negative one); prints each",
    )
    ev.add_argument(
        "--env",
        type=_pde_name,
        default=None,
        help="apply the run's shared law (l0-local-*, l1-local-*) zero-shot to another PDE of "
        "its family with the same window and local parameters (e.g. ks-88 for a ks run)",
    )
    ev.add_argument("--quiet", action="store_true", help="no progress display")
    ev.set_defaults(run=evaluate_command)


def _equations_parser(commands, common: argparse.ArgumentParser) -> None:
    eq = commands.add_parser(
        "equations", help="print a run's learned control laws", parents=[common]
    )
    eq.add_argument("run_dir")
    eq.add_argument(
        "--policy",
        choices=("final", "selected"),
        default="final",
        help="the final actor or the one selected on the validation set",
    )
    eq.add_argument(
        "--observed",
        action="store_true",
        help="in the observed (scaled) parameter instead of the physical one",
    )
    eq.add_argument("--latex", action="store_true", help="print the laws in LaTeX")
    eq.add_argument(
        "--as-learned",
        action="store_true",
        help="the law as learned, not collapsed through the PDE's identities among the local "
        "parameters (KS: fc^2 + fs^2 = mu^2)",
    )
    eq.add_argument(
        "--card",
        action="store_true",
        help="each actuator's law with its terms' contributions on on-policy states, by kind "
        "(Markdown)",
    )
    eq.add_argument("--precision", type=int, default=3)
    eq.set_defaults(run=equations_command)


def _prune_parser(commands, common: argparse.ArgumentParser) -> None:
    from sparsepolicy.experiments.config import PruneConfig
    from sparsepolicy.policies.pruning import BUDGET_SCOPES, SELECTIONS

    pr = commands.add_parser(
        "prune",
        help="prune a finished run to a term budget and fine-tune it into a new run",
        parents=[common],
    )
    pr.add_argument("run_dir", help="a finished l0-/l1-poly-* or l0-/l1-local-* run")
    pr.add_argument("--terms", type=int, required=True, help="term budget (see --per)")
    pr.add_argument(
        "--per",
        choices=BUDGET_SCOPES,
        default="actuator",
        help="the budget applies to each actuator's law or to the whole law",
    )
    pr.add_argument(
        "--selection",
        choices=("auto", *SELECTIONS),
        default=PruneConfig.selection,
        help="the largest terms by contribution, forward selection with a least-squares "
        "refit, or the PDE's measured default (docs/few-term-laws.md)",
    )
    pr.add_argument(
        "--steps",
        type=int,
        default=PruneConfig.steps,
        help="prune in this many steps spread over the fine-tuning, halving the budget down "
        "to --terms (3 with --terms 5: 20, 10, then 5 per actuator)",
    )
    pr.add_argument(
        "--episodes",
        type=int,
        default=None,
        help="fine-tuning episodes (default: a quarter of the source run's)",
    )
    pr.add_argument("--out", required=True, help="the new run directory")
    pr.add_argument("--resume", action="store_true", help="continue an interrupted prune")
    pr.add_argument("--overwrite", action="store_true", help="replace another run in --out")
    pr.add_argument("--quiet", action="store_true", help="no progress display")
    pr.set_defaults(run=prune_command)


def _compare_parser(commands, common: argparse.ArgumentParser) -> None:
    cmp = commands.add_parser(
        "compare",
        help="do the runs below A beat those below B? c1 with intervals and a verdict per set",
        parents=[common],
    )
    cmp.add_argument("a", help="a directory of runs of one agent on one PDE (any seeds)")
    cmp.add_argument(
        "b",
        help="another, of the same PDE (e.g. the default's runs), or 'feedback' or "
        "'zero-action': that law on A's PDE and evaluation plan",
    )
    cmp.add_argument(
        "--policy",
        choices=("final", "selected"),
        default="selected",
        help="the actors selected on the validation set, or the final ones",
    )
    cmp.add_argument("--csv", default=None, help="also write the table to this CSV file")
    cmp.set_defaults(run=compare_command)


def _simulate_parser(commands, common: argparse.ArgumentParser) -> None:
    sim = commands.add_parser(
        "simulate", help="run a fixed policy on a PDE env, report costs", parents=[common]
    )
    _env_flag(sim)
    sim.add_argument("--policy", choices=POLICIES, default="zero")
    sim.add_argument(
        "--mu",
        type=_parse_mu,
        default=None,
        help="fix the parameter (KS: mu; CDR: nu,c,r); default: training grid",
    )
    sim.add_argument("--num-envs", type=int, default=4)
    sim.add_argument("--noise", type=float, default=0.0, help="sensor noise std")
    sim.add_argument("--seed", type=int, default=0)
    sim.add_argument("--out", default=None, help="directory for episodes.csv and space_time.png")
    sim.set_defaults(run=simulate)


def _identify_parser(commands, common: argparse.ArgumentParser) -> None:
    ident = commands.add_parser(
        "identify",
        help="fit a sparse model of a PDE's dynamics, in its own terms (a task's: of its "
        "observation), from a few episodes",
        parents=[common],
    )
    _env_flag(ident)
    ident.add_argument(
        "--steps",
        type=int,
        default=2000,
        help="real control steps to spend, on the fit's episodes and one more per eight of "
        "them, held out to measure it (default: 2000)",
    )
    ident.add_argument(
        "--num-envs", type=int, default=8, help="episodes of the fit, side by side (default: 8)"
    )
    ident.add_argument(
        "--seed", type=int, default=0, help="offset of the episodes' seeds (default: 0)"
    )
    ident.add_argument(
        "--tolerance",
        type=float,
        default=0.01,
        help="smallest RMS contribution of a kept term, relative to the step's (default: 0.01)",
    )
    ident.add_argument(
        "--substeps",
        type=_int_or_word,
        default="auto",
        help="a PDE's field model: its solver sub-steps per solver step (default: auto, the "
        "fewest its sub-step control accepts on the data: docs/models.md)",
    )
    ident.add_argument(
        "--degree",
        type=int,
        default=1,
        help="an external task's sensor model: the degree of its polynomial library "
        "(default: 1, measured: docs/models.md)",
    )
    ident.add_argument(
        "--delays",
        type=int,
        default=0,
        help="an external task's sensor model: the past observations and actions it reads "
        "(default: 0)",
    )
    ident.add_argument("--out", default=None, help="directory for model.json (default: none)")
    ident.set_defaults(run=identify_command)
    model = commands.add_parser(
        "model",
        help="print a saved model (identify --out, or a model-based run) with its held-out "
        "errors, and each refit's",
        parents=[common],
    )
    model.add_argument("path", help="a model.json, or the directory holding one (a run)")
    model.set_defaults(run=model_command)


def identify_command(args: argparse.Namespace) -> int:
    """Fit a model of ``--env`` (a field model of a PDE, a sensor model of a task) and print
    it with its errors."""
    from sparsepolicy.envs import pde_entry
    from sparsepolicy.experiments.identify import identify, save_identification

    if args.steps < 1 or args.num_envs < 1:
        raise ValueError(f"--steps and --num-envs must be >= 1; got {args.steps}, {args.num_envs}")
    if not 0 <= args.tolerance < 1:
        raise ValueError(f"--tolerance must be in [0, 1); got {args.tolerance}")
    if not 1 <= args.degree <= 3:
        raise ValueError(f"--degree must be in [1, 3]; got {args.degree}")
    if not 0 <= args.delays <= 16:
        raise ValueError(f"--delays must be in [0, 16]; got {args.delays}")
    substeps = args.substeps
    if substeps != "auto" and not (isinstance(substeps, int) and 1 <= substeps <= 64):
        raise ValueError(f"--substeps must be 'auto' or an integer in [1, 64]; got {substeps}")
    task = pde_entry(args.env).is_task
    options = {"degree": args.degree, "delays": args.delays} if task else {"substeps": substeps}
    result = identify(
        args.env, args.steps, args.num_envs, args.seed, tolerance=args.tolerance, **options
    )
    print(result.report())
    if args.out is not None:
        print(f"model written to {save_identification(result, args.out)}")
    return 0


def model_command(args: argparse.Namespace) -> int:
    """Print the model of ``path`` as ``identify`` did, then each refit's (a run's
    ``models/refit-<k>``)."""
    import json

    path = Path(args.path)
    file = path / "model.json" if path.is_dir() else path
    if not file.is_file():
        raise ValueError(f"{args.path}: no model.json there (sparsepolicy identify --out DIR)")
    record = json.loads(file.read_text())
    if "equation" not in record:
        raise ValueError(f"{file} is not a saved model")
    print(record.get("report", record["equation"]))
    refits = path / "models"
    if path.is_dir() and refits.is_dir():
        for k in range(1, len(list(refits.glob("refit-*"))) + 1):
            refit = json.loads((refits / f"refit-{k}" / "model.json").read_text())
            print(f"\nrefit {k}:")
            print(refit.get("report", refit["equation"]))
    return 0


def _check_parser(commands, common: argparse.ArgumentParser) -> None:
    check = commands.add_parser(
        "check",
        help="is a PDE ready for training? check_pde, printing what it checked",
        parents=[common],
    )
    _env_flag(check)
    check.add_argument(
        "--steps",
        type=int,
        default=None,
        help="control steps of each checked episode (default: the PDE's whole episode)",
    )
    check.set_defaults(run=check_command)


def _modes_parser(commands, common: argparse.ArgumentParser) -> None:
    modes = commands.add_parser(
        "modes",
        help="can the sensors and actuators hold the PDE at 0? its unstable modes, seen or not",
        parents=[common],
    )
    _env_flag(modes)
    modes.add_argument(
        "--mu",
        type=_parse_mu,
        default=None,
        help="one parameter (KS: mu; CDR: nu,c,r); default: the training box's ends and the "
        "test points",
    )
    modes.set_defaults(run=modes_command)


def _debug() -> bool:
    """``--debug`` (or ``SPARSEPOLICY_DEBUG=1``): show tracebacks instead of messages."""
    return _DEBUG or os.environ.get("SPARSEPOLICY_DEBUG", "") not in ("", "0")


_DEBUG = False


def _interrupted(args: argparse.Namespace) -> str:
    """What to run to continue after Ctrl-C: every command that writes runs resumes."""
    if args.command == "train":
        target = args.resume or args.out
        return f"; continue with: sparsepolicy train --resume {target}" if target else ""
    if args.command == "prune":
        return "; continue with the same command and --resume"
    if args.command in ("sweep", "reproduce"):
        return "; rerun the same command to resume"
    return ""


def main(argv: list[str] | None = None) -> int:
    """Run the command line; every error a user can cause ends as one message on stderr and an
    exit code (2: bad input, a PDE of one's own that is wrong, a file that cannot be written;
    130: Ctrl-C; 128 + the signal for a stopped sweep), never a traceback (``--debug`` shows
    one)."""
    global _DEBUG
    argv = sys.argv[1:] if argv is None else list(argv)
    _DEBUG = "--debug" in argv
    args = build_parser().parse_args(argv)
    if args.command == "reproduce" and args.out is None:
        from sparsepolicy.experiments.study import default_study_directory

        args.out = default_study_directory(args.env, args.preset)
    from sparsepolicy._memory import keep_freed_memory
    from sparsepolicy._threads import set_threads
    from sparsepolicy.experiments.sweep import SweepStopped

    try:
        set_threads(args.threads)
        keep_freed_memory()
        with _env_workers(args.env_workers):
            return args.run(args)
    except KeyboardInterrupt:
        if _debug():
            raise
        print(f"stopped by Ctrl-C{_interrupted(args)}", file=sys.stderr)
        return 130
    except SweepStopped as err:
        print(f"{err}: workers stopped; rerun the same command to resume", file=sys.stderr)
        return 128 + err.signum
    except (ValueError, OSError) as err:  # bad input, a wrong PDE, a file that cannot be written
        if _debug():
            raise
        print(f"error: {err}", file=sys.stderr)
        return 2


@contextlib.contextmanager
def _env_workers(workers: int | None):
    """``--env-workers`` as ``SPARSEPOLICY_ENV_WORKERS`` while the command runs: the vector
    envs of this process read it, and the sweep's and Ray's workers inherit it."""
    from sparsepolicy.envs.task_vector import ENV_WORKERS_VARIABLE

    if workers is None:
        yield
        return
    if workers < 0:
        raise ValueError(f"--env-workers must be an integer >= 0; got {workers}")
    before = os.environ.get(ENV_WORKERS_VARIABLE)
    os.environ[ENV_WORKERS_VARIABLE] = str(workers)
    try:
        yield
    finally:
        if before is None:
            del os.environ[ENV_WORKERS_VARIABLE]
        else:
            os.environ[ENV_WORKERS_VARIABLE] = before


def entry() -> None:
    """The console script: :func:`main`, then the exit. After Ctrl-C the process ends at once
    (``os._exit``, once stdout and stderr are flushed): the run's files are closed by then and
    crash-safe, and a library's thread that the interrupt left running would otherwise keep
    the interpreter from exiting (seen on CI: a train process still alive 300 s after its
    Ctrl-C)."""
    code = main()
    if code == 130:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    raise SystemExit(code)


if __name__ == "__main__":
    entry()
