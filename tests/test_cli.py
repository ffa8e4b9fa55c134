import csv
import json
import shutil

import pytest

from sparsepolicy.cli import main


def test_simulate_writes_results(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["simulate", "--env", "cdr", "--num-envs", "2", "--out", str(out)]) == 0
    rows = list(csv.DictReader(open(out / "episodes.csv")))
    assert len(rows) == 2 and float(rows[0]["mean_c1"]) > 0
    assert (out / "space_time.png").stat().st_size > 1000
    assert "mean c1" in capsys.readouterr().out


@pytest.mark.parametrize(
    "argv, message",
    [
        (["simulate", "--env", "ks", "--mu", "0.5"], "admissible range"),
        (["simulate", "--env", "cdr", "--mu", "0.1"], "3 value"),
        (["simulate", "--num-envs", "0"], "num-envs"),
    ],
)
def test_simulate_rejects_bad_arguments(argv, message, capsys):
    assert main(argv) == 2
    assert message in capsys.readouterr().err


def test_modes_says_whether_a_layout_can_hold_the_pde_at_zero(tmp_path, capsys, monkeypatch):
    assert main(["modes", "--env", "ks", "--mu", "0.1"]) == 0
    out = capsys.readouterr().out
    assert "every unstable mode is seen by a sensor and reached by an actuator" in out
    # a 4-jet KS of one's own: its second mode is hidden at every parameter
    (tmp_path / "ks4.py").write_text(
        "from sparsepolicy.envs import KuramotoSivashinsky\n"
        "def make():\n    return KuramotoSivashinsky(n_actuators=4)\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    assert main(["modes", "--env", "ks4:make"]) == 0
    out = capsys.readouterr().out
    rows = [line.split() for line in out.splitlines() if line.startswith("interpolation")]
    assert rows[0][-5:] == ["6", "1", "1", "0.220", "0.220"]
    assert "at training low, training high, interpolation, extrapolation: unstable" in out
    assert main(["modes", "--env", "ks", "--mu", "3"]) == 2
    assert "admissible range" in capsys.readouterr().err


def test_train_evaluate_equations_and_resume_through_the_cli(tmp_path, capsys):
    out = tmp_path / "run"
    argv = [
        "train",
        "--env",
        "cdr",
        "--agent",
        "l0-poly-td3",
        "--preset",
        "smoke",
        "--episodes",
        "16",
        "--out",
        str(out),
        "--quiet",
        "--td3-batch-size",
        "32",
        "--checkpoint-every",
        "8",
    ]
    assert main(argv) == 0
    config = json.loads((out / "config.json").read_text())
    assert config["episodes"] == 16 and config["td3"]["batch_size"] == 32
    metrics = (out / "metrics.csv").read_text()
    assert main(["train", "--resume", str(out), "--quiet"]) == 0  # finished: nothing to redo
    assert (out / "metrics.csv").read_text() == metrics
    provenance = json.loads((out / "provenance.json").read_text())
    assert provenance["created"]["threads"]["torch_threads"] == 1  # one unless asked
    assert main(["evaluate", str(out), "--n", "2", "--quiet"]) == 0
    assert "extrapolation" in capsys.readouterr().out
    # final and selected are one actor: evaluated once, said so
    shutil.copyfile(out / "actor.safetensors", out / "actor_selected.safetensors")
    assert main(["evaluate", str(out), "--n", "2", "--quiet"]) == 0
    text = capsys.readouterr().out
    assert text.count("(means over parameters)") == 1 and "is the final one" in text
    # at parameters of one's choice: the protocol's own extrapolation set, given by hand,
    # scores exactly what the protocol scores (the same resets and noise), clean and noisy
    from sparsepolicy.experiments.config import read_run_config
    from sparsepolicy.experiments.evaluate import evaluate_run, evaluation_sets

    protocol = [r for r in evaluate_run(out, 2) if r["set"] == "extrapolation"]
    mu = evaluation_sets(read_run_config(out).pde_entry.pde.parameters, 2)["extrapolation"]
    custom = evaluate_run(out, mu=mu)
    assert [r["set"] for r in custom] == ["custom"] * 4
    assert [r["c1"] for r in custom] == [r["c1"] for r in protocol]
    # the CLI prints each parameter's row (its mu rounded to 6 digits in the flag)
    flags = [f"--mu={r['mu'].replace(' ', ',')}" for r in protocol[:2]]
    assert main(["evaluate", str(out), "--policy", "final", *flags]) == 0
    lines = [ln.split() for ln in capsys.readouterr().out.splitlines()]
    printed = [float(ln[-2]) for ln in lines if len(ln) == 7]  # 3 mu, noise, return, c1, c2
    assert printed == pytest.approx([r["c1"] for r in protocol], rel=1e-4)
    assert main(["evaluate", str(out), "--mu=0.5,0.2,0.2"]) == 2
    assert "admissible range" in capsys.readouterr().err
    assert main(["equations", str(out)]) == 0
    text = capsys.readouterr().out
    assert text.startswith("a1 = tanh(") and "physical" in text
    assert main(["equations", str(out), "--latex"]) == 0
    assert "\\tanh" in capsys.readouterr().out


def test_train_refuses_bad_flags_with_the_field_name(tmp_path, capsys):
    assert main(["train", "--out", str(tmp_path / "r"), "--episodes", "0", "--quiet"]) == 2
    assert "episodes must be in [1, " in capsys.readouterr().err
    assert main(["train", "--out", str(tmp_path / "r"), "--td3-tau", "2", "--quiet"]) == 2
    assert "td3.tau" in capsys.readouterr().err
    assert main(["evaluate", str(tmp_path / "missing")]) == 2
    assert "not a run directory" in capsys.readouterr().err


def test_every_section_field_is_a_typed_flag():
    from sparsepolicy.cli import _train_config, build_parser

    args = build_parser().parse_args(
        [
            "train",
            "--agent",
            "l0-poly-ppo",
            "--out",
            "x",
            "--ppo-actor-hidden",
            "32,16",
            "--ppo-epochs",
            "4",
            "--sac-alpha-lr",
            "0.002",
            "--td3-normalize",
            "true",
            "--td3-critic-precision",
            "bfloat16",
        ]
    )
    cfg = _train_config(args)
    assert cfg.ppo.actor_hidden == (32, 16) and cfg.ppo.epochs == 4
    assert cfg.sac.alpha_lr == 0.002
    assert cfg.td3.normalize is True and cfg.td3.critic_precision == "bfloat16"


def test_resume_tells_the_flags_given_from_the_parsers_own_defaults():
    from sparsepolicy.cli import _config_flags_given, build_parser

    args = build_parser().parse_args(["train", "--resume", "run"])
    assert _config_flags_given(args) == []
    # the defaults live in the parser only: changed there, a bare --resume still gives no flag
    args.parser.set_defaults(env="cdr", agent="td3", seed=7, preset="smoke", degree=2)
    assert _config_flags_given(args.parser.parse_args(["--resume", "run"])) == []
    flags = ["--seed", "3", "--preset", "paper", "--config", "c.yaml", "--degree", "3"]
    args = build_parser().parse_args(["train", "--resume", "run", *flags, "--prune-terms", "4"])
    assert _config_flags_given(args) == [*flags[::2], "--prune-terms"]


def test_a_preset_that_names_its_agent_is_the_default_agent_of_every_command():
    from sparsepolicy.cli import _sweep_plan, _train_config, build_parser
    from sparsepolicy.experiments.config import REPRODUCE_AGENTS

    parse = build_parser().parse_args
    assert _train_config(parse(["train", "--preset", "fast"])).agent == "l0-local-apg"
    assert _train_config(parse(["train", "--env", "cdr", "--preset", "fast"])).agent == (
        "l1-local-ars"
    )
    assert _train_config(parse(["train"])).agent == "l0-poly-td3"
    assert _sweep_plan(parse(["sweep", "--out", "d", "--preset", "fast"]))[0] == ["l0-local-apg"]
    assert _sweep_plan(parse(["reproduce"]))[0] == list(REPRODUCE_AGENTS)
    with pytest.raises(ValueError, match="agent: the preset 'fast' of ks trains"):
        _train_config(parse(["train", "--preset", "fast", "--agent", "l0-local-td3"]))


def test_seeds_are_a_count_or_a_list():
    from sparsepolicy.cli import _sweep_plan, build_parser

    def seeds(text):
        return _sweep_plan(build_parser().parse_args(["reproduce", "--seeds", text]))[1]

    assert seeds("8") == [1, 7, 92, 256, 2, 3, 4, 5]  # the paper's four, then the smallest
    assert seeds("2") == [1, 7] and seeds("1") == [1]
    assert seeds("7,") == [7] and seeds("256,1") == [256, 1]
    with pytest.raises(ValueError, match="a count must be >= 1; got 0"):
        seeds("0")
    with pytest.raises(ValueError, match="a count or comma-separated integers; got 'x'"):
        seeds("x")


def test_sweep_command_runs_and_reports(tmp_path, capsys):
    argv = [
        "sweep",
        "--env",
        "cdr",
        "--agents",
        "l1-poly-td3",
        "--seeds",
        "1,2",
        "--preset",
        "smoke",
        "--episodes",
        "8",
        "--out",
        str(tmp_path),
        "--quiet",
        "--workers",
        "2",
    ]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert out.count("trained") == 2 and "2 of 2 jobs finished; 0 failed" in out
    assert main(argv) == 0
    assert capsys.readouterr().out.count("skipped") == 2
    assert main([*argv[:-2], "--seeds", "x"]) == 2


def test_check_runs_check_pde_and_prints_what_it_checked(tmp_path, capsys, monkeypatch):
    assert main(["check", "--env", "cdr", "--steps", "5"]) == 0
    out = capsys.readouterr().out
    assert "zero action: two seeded episodes of 5 control steps" in out
    assert "check_env" in out and out.rstrip().endswith("cdr is ready for training")
    # a PDE of one's own that blows up: each failure named, exit 2
    (tmp_path / "hot.py").write_text(
        "from sparsepolicy.envs import KuramotoSivashinsky\n"
        "class Hot(KuramotoSivashinsky):\n"
        "    def linear_symbol(self, mu):\n"
        "        return 50.0 + 0.0 * super().linear_symbol(mu)\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    assert main(["check", "--env", "hot:Hot", "--steps", "50"]) == 2
    assert "Hot failed check_pde:\n- Hot blows up before control starts" in capsys.readouterr().err
