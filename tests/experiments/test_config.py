import json
from dataclasses import replace

import pytest

from sparsepolicy.agents import TD3Config
from sparsepolicy.experiments import TrainConfig, load_config, preset
from sparsepolicy.experiments.config import AGENTS, preset_agent


def test_presets_exist_for_both_pdes_and_validate():
    for name in ("smoke", "default", "fast", "paper"):
        for env in ("ks", "cdr"):
            cfg = preset(name, env)
            assert cfg.env == env
    assert preset("paper", "ks").episodes == 10_000
    assert preset("paper", "ks").warmup_episodes == 500


def test_the_fast_preset_trains_the_pdes_quickest_measured_law():
    ks = preset("fast", "ks")
    # the agent's own measured budget, not the default preset's 200 TD3 episodes
    assert (ks.agent, ks.episodes, ks.num_envs, ks.l0_penalty) == ("l0-local-apg", 72, 18, 2e-3)
    assert preset("fast", "ks", agent="l0-local-apg", seed=7) == preset("fast", "ks", seed=7)
    assert preset("fast", "ks", agent=None) == ks  # None: the CLI's "not given"
    cdr = preset("fast", "cdr")  # CDR's own: random search pruned to 10 terms
    assert (cdr.agent, cdr.num_envs, cdr.prune.terms, cdr.prune.at_episode) == (
        "l1-local-ars",
        144,
        10,
        4320,
    )
    assert preset_agent("fast", "burgers") == "l0-local-apg"
    assert preset_agent("default", "ks") is None
    with pytest.raises(ValueError, match="agent: the preset 'fast' of ks trains 'l0-local-apg'"):
        preset("fast", "ks", agent="td3")
    with pytest.raises(ValueError, match=r"preset must be one of \['default', 'fast'"):
        preset_agent("quick", "ks")


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("episodes", 0, r"episodes must be in \[1, "),
        ("agent", "a2c", "agent must be one of"),
        ("env", "navier-stokes", "env: no PDE named 'navier-stokes'; registered: "),
        ("schedule", "sometimes", "schedule must be"),
        ("l0_penalty", -1.0, "l0_penalty must be >= 0"),
        ("max_episode_steps", 0, "max_episode_steps"),
        ("parameter_degree", -1, r"parameter_degree must be None or an integer in \[0, "),
        ("parameter_degree", "one", r"parameter_degree must be an integer or None"),
    ],
)
def test_invalid_values_name_the_field(field, value, message):
    with pytest.raises(ValueError, match=message):
        TrainConfig.from_dict({field: value})


def test_unknown_fields_are_refused():
    with pytest.raises(ValueError, match="unknown config fields"):
        TrainConfig.from_dict({"episodez": 3})
    with pytest.raises(ValueError, match="unknown td3 fields"):
        TrainConfig.from_dict({"td3": {"lr": 1}})
    with pytest.raises(ValueError, match=r"td3\.tau"):
        TrainConfig.from_dict({"td3": {"tau": 0}})


@pytest.mark.parametrize("suffix", [".json", ".yaml", ".toml"])
def test_config_files_round_trip(tmp_path, suffix):
    path = tmp_path / f"run{suffix}"
    if suffix == ".json":
        path.write_text(json.dumps({"episodes": 7, "td3": {"batch_size": 64}}))
    elif suffix == ".yaml":
        path.write_text("episodes: 7\ntd3:\n  batch_size: 64\n")
    else:
        path.write_text("episodes = 7\n[td3]\nbatch_size = 64\n")
    cfg = load_config(path)
    assert cfg.episodes == 7 and cfg.td3.batch_size == 64
    assert TrainConfig.from_dict(cfg.to_dict()) == cfg
    assert isinstance(cfg.td3, TD3Config)


def test_bad_config_file(tmp_path):
    path = tmp_path / "run.ini"
    path.write_text("x")
    with pytest.raises(ValueError, match=r"\.yaml, \.yml, \.toml or \.json"):
        load_config(path)
    path = tmp_path / "run.json"
    path.write_text("{not json")
    with pytest.raises(ValueError, match="cannot parse"):
        load_config(path)


def test_algorithm_sections_round_trip_and_validate(tmp_path):
    path = tmp_path / "run.yaml"
    path.write_text(
        "agent: l0-poly-sac\nsac:\n  alpha_lr: 0.001\n  critic_hidden: [64, 64]\n"
        "ppo:\n  epochs: 3\nddpg:\n  tau: 0.01\n"
    )
    cfg = load_config(path)
    assert cfg.algorithm == "sac" and cfg.algorithm_config.alpha_lr == 1e-3
    assert cfg.sac.critic_hidden == (64, 64) and cfg.ppo.epochs == 3 and cfg.ddpg.tau == 0.01
    assert TrainConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg
    with pytest.raises(ValueError, match="unknown sac fields"):
        TrainConfig.from_dict({"sac": {"lr": 1}})
    with pytest.raises(ValueError, match=r"ppo\.epochs must be >= 1"):
        TrainConfig.from_dict({"ppo": {"epochs": 0}})


def test_agent_overrides_apply_on_top_of_the_section():
    tuned = preset("default", "ks", agent="td3-tuned", td3={"actor_lr": 1e-4})
    assert tuned.algorithm_config.normalize and tuned.algorithm_config.actor_lr == 1e-4
    assert not tuned.td3.normalize  # the section itself is what the user set
    assert preset("default", "ks", agent="ddpg").algorithm_config.n_critics == 1


def test_the_tuned_dnn_with_a_local_critic_is_the_tuned_dnn_but_for_its_critic():
    """``td3-tuned-local``: td3-tuned's normalisation, clipping and small initial output, with
    one narrow Q network shared by the actuators (the critic the DNN learns with on 64 jets);
    the critic's fields are defaults, so a user's flag replaces them."""
    tuned = preset("default", "kolmogorov-8x8", agent="td3-tuned")
    local = preset("default", "kolmogorov-8x8", agent="td3-tuned-local")
    assert local.algorithm_config.critic == "local" and tuned.algorithm_config.critic == "global"
    assert local.algorithm_config.critic_hidden == (64, 64)
    assert replace(local.algorithm_config, critic="global", critic_hidden=(256, 256)) == (
        tuned.algorithm_config
    )
    assert AGENTS["td3-tuned-local"].init_bound == AGENTS["td3-tuned"].init_bound
    user = preset("default", "kolmogorov-8x8", agent="td3-tuned-local", td3={"critic": "global"})
    assert user.algorithm_config.critic == "global"


def test_a_run_written_before_a_field_existed_reads_with_the_fields_legacy_value(tmp_path):
    from dataclasses import asdict

    from sparsepolicy.experiments.config import read_run_config

    stored = asdict(preset("smoke", "ks"))
    del stored["l0_penalty_growth"]  # a config.json written before the continuation existed
    del stored["device"], stored["env_device"]  # ... and before the device path
    del stored["parameter_degree"]  # ... and before the parameters' degree cap
    (tmp_path / "config.json").write_text(json.dumps(stored))
    config = read_run_config(tmp_path)
    assert config.l0_penalty_growth == 1.0 and config.device == config.env_device == "cpu"
    assert config.parameter_degree is None
    del stored["agent"]  # a field every run has written: its absence is a broken file
    (tmp_path / "config.json").write_text(json.dumps(stored))
    with pytest.raises(ValueError, match=r"lacks the config fields \['agent'\]"):
        read_run_config(tmp_path)


def test_a_run_written_before_actor_precision_existed_keeps_an_fp32_actor(tmp_path):
    from dataclasses import asdict

    from sparsepolicy.experiments.config import read_run_config

    stored = asdict(preset("smoke", "ks", agent="td3"))
    del stored["td3"]["actor_precision"], stored["ddpg"]["actor_precision"]
    (tmp_path / "config.json").write_text(json.dumps(stored))
    config = read_run_config(tmp_path)
    assert config.td3.actor_precision == config.ddpg.actor_precision == "float32"


def test_every_agent_is_a_typed_spec_of_a_registered_algorithm():
    from sparsepolicy.agents import ALGORITHMS
    from sparsepolicy.experiments.config import AGENTS, DICTIONARY_ACTORS, AgentSpec
    from sparsepolicy.policies.distill import DISTILL_METHODS

    for name, spec in AGENTS.items():
        assert isinstance(spec, AgentSpec) and spec.name == name
        assert spec.algorithm in ALGORITHMS
        assert spec.has_law == (spec.actor in DICTIONARY_ACTORS.values())
        assert (spec.sparsity in ("l0", "l1")) if spec.has_law else spec.sparsity is None
        assert spec.distill is None or (spec.distill in DISTILL_METHODS and not spec.has_law)
    for algorithm, (agent_cls, _) in ALGORITHMS.items():
        # each algorithm: its DNN (unless it trains none: ARS) and its sparse laws
        laws = {f"{s}-{a}-{algorithm}" for s in agent_cls.sparsities for a in DICTIONARY_ACTORS}
        assert laws <= set(AGENTS)
        if agent_cls.trains_mlp:
            assert AGENTS[algorithm].actor == "mlp" and AGENTS[algorithm].observe_mu
        else:
            assert algorithm not in AGENTS


def test_every_algorithm_has_its_config_section_and_every_section_an_algorithm():
    from dataclasses import fields, is_dataclass

    from sparsepolicy.agents import ALGORITHMS
    from sparsepolicy.experiments.config import SECTIONS, PruneConfig

    sections = {
        f.name: f.default_factory for f in fields(TrainConfig) if is_dataclass(f.default_factory)
    }
    assert sections == {
        **{name: cls for name, (_, cls) in ALGORITHMS.items()},
        "prune": PruneConfig,
    }
    assert sections == SECTIONS


def test_every_field_carries_its_help_as_metadata():
    from dataclasses import fields

    for f in fields(TrainConfig):
        assert len(f.metadata.get("help", "")) > 10, f.name


def test_a_stored_config_takes_the_default_of_each_field_added_after_the_first_format(tmp_path):
    from dataclasses import asdict, fields

    from sparsepolicy.experiments.config import FIRST_FORMAT_FIELDS, read_run_config

    added = {f.name for f in fields(TrainConfig)} - FIRST_FORMAT_FIELDS
    assert {"l0_penalty_growth", "device", "parameter_degree"} <= added
    config = preset("smoke", "cdr")  # sets none of them: each has its default
    stored = {k: v for k, v in asdict(config).items() if k not in added}
    (tmp_path / "config.json").write_text(json.dumps(stored))
    assert read_run_config(tmp_path) == config


@pytest.mark.parametrize("env", ["ks", "cdr"])
def test_smoke_is_a_few_rounds_for_every_agent_its_own_round_size_kept(env):
    from sparsepolicy.experiments.config import AGENTS

    for agent, spec in AGENTS.items():
        config = preset("smoke", env, agent=agent)
        # the critic-free trainers set their own rounds (a population, a batch of rollouts):
        # smoke keeps their size and runs two of them, evaluated once at the end
        own = spec.defaults.get("num_envs")
        assert config.num_envs == (own or 8), agent
        assert config.rounds <= 2, (agent, config.episodes, config.num_envs)
        assert config.eval_every in (0, config.episodes) or own is None, agent
    # a budget the user sets still wins
    assert preset("smoke", env, agent="l1-local-ars", episodes=144 * 3).rounds == 3


def test_the_gates_settle_over_the_last_rounds():
    config = preset("default", "fisher-kpp", agent="l0-local-apg")  # 4 rounds of 18
    assert config.gate_settling == 0.5  # the gradient agents' measured default
    assert [config.gate_settling_at(e) for e in (0, 18, 36, 54)] == [0, 0, 0, 1]
    wider = preset("default", "fisher-kpp", agent="l0-local-apg", gate_settling=0.75)
    assert [wider.gate_settling_at(e) for e in (0, 18, 36, 54)] == [0, 0, 0.5, 1]
    assert preset("default", "ks", agent="l0-local-td3").gate_settling == 0.0  # the paper's
    with pytest.raises(ValueError, match="gate_settling: agent 'l1-local-apg' has no L0 gates"):
        preset("default", "ks", agent="l1-local-apg", gate_settling=0.5)
    with pytest.raises(ValueError, match=r"gate_settling must be in \[0, 1\]"):
        preset("default", "ks", agent="l0-local-apg", gate_settling=2.0)
