"""``sparsepolicy train --help``: grouped, short, every flag a sentence with the default a run
gets; ``--help-all`` adds each algorithm's flags."""

import re
from dataclasses import fields

import pytest

from sparsepolicy.agents import ALGORITHMS
from sparsepolicy.cli import _config_flags, _shown, build_parser
from sparsepolicy.envs import IdentifiedPDE, pde_entry, registered_pdes
from sparsepolicy.envs import registry as registry_module
from sparsepolicy.experiments.config import (
    AGENTS,
    FIELD_GROUPS,
    SECTIONS,
    TrainConfig,
    preset,
    preset_agent,
)
from sparsepolicy.experiments.presets import pde_presets

#: The most lines ``train --help`` may take on an 80-column terminal (116 when written; 363
#: before it had groups, each algorithm's flags behind --help-all and short metavars).
MAX_HELP_LINES = 120
#: What a help text that only echoes its flag's name looks like ("TD3 gamma").
NAME_ONLY = re.compile(r"^[A-Z0-9]+ \w+$")
#: The flags of ``train`` that take a value but have no default: not given means none.
NO_DEFAULT = {"--out", "--resume", "--config"}


def _help(capsys, monkeypatch, flag: str) -> str:
    """The help of ``train`` on an 80-column terminal, listing only the built-in PDEs: other
    tests register PDEs of their own in this process, and ``--env`` names every registered one."""
    monkeypatch.setenv("COLUMNS", "80")
    built_in = {
        name: entry for name, entry in registry_module._REGISTRY.items() if _built_in(entry)
    }
    monkeypatch.setattr(registry_module, "_REGISTRY", built_in)
    with pytest.raises(SystemExit) as exit_:
        build_parser().parse_args(["train", flag])
    assert exit_.value.code == 0
    return capsys.readouterr().out


def _built_in(entry) -> bool:
    """Whether ``entry`` is one of the package's own PDEs: its class is defined in ``envs``,
    and it is neither an external task nor an identified model (which tests register)."""
    if entry.is_task:
        return False
    pde = entry.pde
    return type(pde).__module__.startswith("sparsepolicy.envs.") and not isinstance(
        pde, IdentifiedPDE
    )


def _entries(text: str) -> dict[str, tuple[bool, str]]:
    """Each flag of a help text (its first option string) -> whether it takes a value (has a
    metavar) and its help, lines joined."""
    entries: dict[str, tuple[bool, list[str]]] = {}
    current = None
    for line in text.splitlines():
        match = re.match(r"^  (-[\w-]+)(?:, -[\w-]+)*( [A-Z][A-Z_,.|]*)?(?:\s{2,}(.*))?$", line)
        if match:
            current = match.group(1)
            entries[current] = (match.group(2) is not None, [match.group(3) or ""])
        elif current and line.startswith(" " * 6):
            entries[current][1].append(line.strip())
        else:
            current = None
    return {
        flag: (value, " ".join(filter(None, parts))) for flag, (value, parts) in entries.items()
    }


def test_train_help_is_short_grouped_and_points_to_help_all(capsys, monkeypatch):
    text = _help(capsys, monkeypatch, "--help")
    assert len(text.splitlines()) <= MAX_HELP_LINES
    algorithms = [g for g in FIELD_GROUPS if g.lower() in ALGORITHMS]
    assert algorithms == ["TD3", "DDPG", "SAC", "PPO", "ARS", "APG"]
    for group in FIELD_GROUPS:
        assert (f"\n{group}:\n" in text) == (group not in algorithms), group
    assert "--help-all shows the flags of each algorithm (TD3, DDPG, SAC, PPO, ARS, APG)" in (
        " ".join(text.split())
    )
    shown = _entries(text)
    assert "--prune-terms" in shown and "--td3-gamma" not in shown
    for flag in _config_flags():
        assert (flag.flag in shown) == (flag.group not in algorithms), flag.flag


def test_help_all_gives_every_flag_a_sentence_and_its_default(capsys, monkeypatch):
    entries = _entries(_help(capsys, monkeypatch, "--help-all"))
    assert {flag.flag for flag in _config_flags()} | {"--env", "--agent", "--seed"} <= set(entries)
    for flag, (takes_a_value, text) in entries.items():
        assert len(text.split()) >= 3 and not NAME_ONLY.match(text), (flag, text)
        if takes_a_value and flag not in NO_DEFAULT:
            assert "(default: " in text, flag


def test_every_config_field_has_a_group_and_a_sentence():
    groups = [f.metadata.get("group") for f in fields(TrainConfig)]
    assert set(groups) == set(FIELD_GROUPS), set(groups) ^ set(FIELD_GROUPS)
    for f in fields(TrainConfig):
        assert len(f.metadata.get("help", "").split()) >= 3, f.name
    for name, section in SECTIONS.items():
        for f in fields(section):
            text = f.metadata.get("help", "")
            assert len(text.split()) >= 3 and not NAME_ONLY.match(text), (name, f.name)


def _shown_default(help_text: str) -> str:
    return re.search(r"\(default: ([^()]*)\)$", help_text).group(1)


def _expected(shown: str, agent: str) -> str:
    """The value a shown default gives ``agent``: ``"0.0005; l0-poly-apg, l0-local-apg:
    0.002"`` is 0.002 for those two agents, 0.0005 for the others."""
    base, *by_agents = shown.split("; ")
    for part in by_agents:
        names, value = part.split(": ")
        if agent in names.split(", "):
            return value
    return base


def _value(config: TrainConfig, path: tuple[str, ...]):
    """The value the run of ``config`` trains with at ``path`` (its algorithm's with the
    agent's overrides)."""
    if len(path) == 1:
        return getattr(config, path[0])
    section = config.algorithm_config if path[0] == config.algorithm else getattr(config, path[0])
    return getattr(section, path[1])


def test_the_default_shown_is_the_one_a_run_gets():
    flags = {flag.path: _shown_default(flag.help) for flag in _config_flags()}
    assert flags[("td3", "gamma")] == "0.99" and flags[("ddpg", "tau")] == "0.001"
    assert flags[("episodes",)] == "from --preset, --agent"
    assert flags[("ars", "horizon")] == "250"  # every ARS agent's measured horizon
    assert flags[("l0_penalty",)] == "0.0005; l0-local-model-apg, l0-poly-apg, l0-local-apg: 0.002"
    assert flags[("td3", "normalize")] == "false; td3-tuned, td3-tuned-local: true"
    assert flags[("td3", "critic")] == "global; td3-tuned-local: local"
    # every other default, for every preset of the PDEs (one PDE of those with the same fields)
    # and every agent it trains
    runs = {}
    for env in registered_pdes():
        if not _built_in(pde_entry(env)):
            continue  # a PDE or task another test registered has presets of its own
        for name, values in pde_presets(pde_entry(env)).items():
            runs.setdefault(repr(values), (name, env))
    for name, env in runs.values():
        own = preset_agent(name, env)
        for agent in [own] if own else AGENTS:
            config = preset(name, env, agent=agent)
            unused = set(ALGORITHMS) - {config.algorithm}  # sections the run does not read
            for path, shown in flags.items():
                if shown.startswith("from --preset") or path[0] in unused:
                    continue
                assert _shown(_value(config, path)) == _expected(shown, agent), (name, agent, path)
