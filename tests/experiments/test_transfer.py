"""A shared law learned on one domain acts on another of its family, zero-shot: the same law
(its coefficients, gates and mask) on the other layout, and a clear refusal where the layout
differs or the law is one per actuator."""

import csv
import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from sparsepolicy.cli import main
from sparsepolicy.envs import local_actor_layout, make_vec, pde_entry
from sparsepolicy.experiments import preset, train
from sparsepolicy.experiments.evaluate import (
    evaluate_policy,
    evaluate_run,
    evaluation_plan,
    load_run_policy,
    transferred_policy,
)
from sparsepolicy.experiments.runs import load_checkpoint
from sparsepolicy.experiments.train import _Run
from sparsepolicy.policies import make_actor


def shared_law(name: str, seed: int = 0, window: int = 3):
    """An L0 shared law on ``name``'s layout with random coefficients and a few closed gates."""
    pde = pde_entry(name).pde
    layout = local_actor_layout(pde, window)
    torch.manual_seed(seed)
    actor = make_actor(
        "local_polynomial",
        obs_dim=len(layout["observation_names"]),
        act_dim=pde.n_actuators,
        **layout,
        sparsity="l0",
    )
    with torch.no_grad():
        actor.dictionary.xi.normal_(0.0, 0.3)
    actor.dictionary.fix_mask(torch.rand_like(actor.dictionary.xi) > 0.3)
    return actor.eval()


def observations(name: str, n: int = 4) -> np.ndarray:
    env = make_vec(pde_entry(name).env_id, n, autoreset_mode="Disabled")
    obs, _ = env.reset(seed=3)
    return obs


@pytest.mark.parametrize(
    ("small", "large", "window", "jets"),
    [("ks", "ks-88", 3, 32), ("ks2d-8x8", "ks2d-16x16", 5, 256)],
)
def test_the_law_moves_to_a_larger_domain_unchanged_and_back_exactly(small, large, window, jets):
    law = shared_law(small, window=window)
    larger = law.on_layout(local_actor_layout(pde_entry(large).pde, window))
    assert (larger.obs_dim, larger.act_dim) == (jets + 1, jets)
    assert str(larger.equations().laws) == str(law.equations().laws)  # one law, the same
    assert larger.active_terms().count == law.active_terms().count
    with torch.no_grad():
        actions = larger(torch.as_tensor(observations(large)))
    assert actions.shape == (4, jets) and torch.all(actions.abs() <= 1)
    back = larger.on_layout(local_actor_layout(pde_entry(small).pde, window))
    obs = torch.as_tensor(observations(small))
    with torch.no_grad():
        torch.testing.assert_close(back(obs), law(obs), rtol=0, atol=0)


def test_a_law_on_another_window_or_other_parameters_is_refused_naming_both():
    law = shared_law("ks")
    with pytest.raises(ValueError, match=r"window_names \['mL1', 'm0', 'mR1'\] here, "):
        law.on_layout(local_actor_layout(pde_entry("cdr").pde, 3))
    with pytest.raises(ValueError, match=r"parameter_names \['fc', 'fs'\] here, \['nu', 'c'"):
        law.on_layout(
            local_actor_layout(pde_entry("cdr").pde, 3) | {"window_names": ["mL1", "m0", "mR1"]}
        )


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    out = tmp_path_factory.mktemp("transfer")
    return {
        agent: train(preset("smoke", "ks", agent=agent, episodes=8), out / agent)
        for agent in ("l0-local-td3", "l0-poly-td3")
    }


def test_evaluate_on_another_pde_runs_the_shared_law_there_and_names_both(runs, capsys):
    rows = evaluate_run(runs["l0-local-td3"], n=2, env="ks-88")
    assert {(r["trained_on"], r["env"]) for r in rows} == {("ks", "ks-88")}
    # the same as running the law rebuilt on ks-88 through ks-88's own protocol
    _, actor, config = load_run_policy(runs["l0-local-td3"])
    larger = actor.on_layout(local_actor_layout(pde_entry("ks-88").pde, 3))
    plan = evaluation_plan(
        pde_entry("ks-88").pde.parameters, replace(config, env="ks-88", eval_episodes=2)
    )

    @torch.no_grad()
    def policy(obs):
        return larger(torch.as_tensor(obs)).numpy()

    expected = evaluate_policy(pde_entry("ks-88").env_id, policy, plan, config.max_episode_steps)
    assert [r["c1"] for r in rows] == [r["c1"] for r in expected]
    assert (
        main(
            [
                "evaluate",
                str(runs["l0-local-td3"]),
                "--env",
                "ks-88",
                "--n",
                "2",
                "--policy",
                "final",
            ]
        )
        == 0
    )
    assert "trained on ks, evaluated zero-shot on ks-88" in capsys.readouterr().out


def test_a_per_actuator_law_is_refused_before_any_rollout(runs, capsys):
    assert main(["evaluate", str(runs["l0-poly-td3"]), "--env", "ks-88"]) == 2
    err = capsys.readouterr().err
    assert "one per actuator of ks's 8; only a shared law (l0-local-*, l1-local-*)" in err


def test_the_transfer_matrix_prints_the_laws_and_the_zero_action_per_size(runs):
    script = Path(__file__).parents[2] / "benchmarks" / "transfer_matrix.py"
    run = str(runs["l0-local-td3"])
    out = subprocess.run(
        [sys.executable, str(script), run, "--envs", "ks,ks-88"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    rows = {line.split()[0]: line for line in out.splitlines() if line.startswith("ks")}
    assert rows["ks"].split()[1] == "8" and rows["ks-88"].split()[1] == "32"
    c1 = np.mean(
        [
            r["c1"]
            for r in evaluate_run(run, which="selected", env="ks-88")
            if r["set"] == "interpolation" and r["noise"] == 0
        ]
    )
    assert f"{c1:.3f} ± 0.000" in rows["ks-88"]


def test_the_feedback_baseline_scores_a_shared_law_from_another_size_on_the_training_grid(runs):
    script = Path(__file__).parents[2] / "benchmarks" / "feedback_baseline.py"
    run = str(runs["l0-local-td3"])
    out = subprocess.run(
        [sys.executable, str(script), "--env", "ks-44", "--gains", "10", "--runs", run],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    row = next(line for line in out.splitlines() if line.startswith("l0-local-td3 seed"))
    assert "(ks)" in row
    _, law, config = load_run_policy(run, "selected")
    policy, _ = transferred_policy(law, config, "ks-44")
    grid = pde_entry("ks-44").pde.parameters.grid_points()
    rows = evaluate_policy(pde_entry("ks-44").env_id, policy, [("grid", grid, 0.0)])
    assert f"{np.mean([r['return'] for r in rows]):.2f}" == row.split(")")[1].split()[0]


def test_reproduce_transfer_evaluates_every_shared_law_on_the_named_sizes(tmp_path, capsys):
    out = tmp_path / "rt"
    args = ["reproduce", "--env", "ks", "--preset", "smoke", "--seeds", "1", "--episodes", "8"]
    assert main([*args, "--agents", "td3", "--transfer", "ks-44", "--out", str(out)]) == 2
    assert "add a shared-law agent to --agents" in capsys.readouterr().err
    assert (
        main(
            [*args, "--agents", "l0-local-td3", "--transfer", "ks-44", "--out", str(out), "--quiet"]
        )
        == 0
    )
    rows = list(csv.DictReader(open(out / "transfer.csv")))
    pairs = {(r["agent"], r["trained_on"], r["env"]) for r in rows}
    assert pairs == {
        ("l0-local-td3", "ks", "ks"),
        ("l0-local-td3", "ks", "ks-44"),
        ("l0-local-td3+prune5", "ks", "ks"),
        ("l0-local-td3+prune5", "ks", "ks-44"),
        ("zero-action", "", "ks"),
        ("zero-action", "", "ks-44"),
    }
    run = out / "runs" / "ks" / "l0-local-td3" / "seed-1"
    direct = [
        r["c1"]
        for r in evaluate_run(run, which="selected", env="ks-44")
        if r["set"] != "validation"
    ]
    shown = [float(r["c1"]) for r in rows if r["agent"] == "l0-local-td3" and r["env"] == "ks-44"]
    assert shown == direct
    report = (out / "report.md").read_text()
    assert (
        "## Zero-shot transfer across domain sizes" in report
        and "| ks (8) | ks-44 (16) |" in report
    )
    assert (out / "figures" / "transfer.png").exists()


def warm_started(source, preset_name: str, agent: str):
    """A run on ks-44 started from ``source``, the source's selected law rebuilt on ks-44, and
    ks-44 observations."""
    run = _Run(preset(preset_name, "ks-44", agent=agent, init_from=str(source)))
    _, law, _ = load_run_policy(source, "selected")
    larger = law.on_layout(local_actor_layout(pde_entry("ks-44").pde, 3))
    return run, larger, torch.as_tensor(observations("ks-44"))


def test_a_warm_start_begins_with_the_source_law_on_the_new_layout(runs):
    run, larger, obs = warm_started(runs["l0-local-td3"], "smoke", "l0-local-td3")
    with torch.no_grad():
        torch.testing.assert_close(run.agent.actor.eval()(obs), larger(obs), rtol=0, atol=0)
        torch.testing.assert_close(run.agent.actor_target(obs), larger(obs), rtol=0, atol=0)
    # its warm-up explores from the law (TD3's Gaussian noise around it), not at random
    rng = np.random.default_rng(0)
    run.collection.begin(0, rng)
    assert run.collection.warmup
    actions = run.collection.action(obs.numpy(), rng)
    noise = run.agent.config.exploration_noise
    assert np.abs(actions - larger(obs).detach().numpy()).max() < 5 * noise
    assert "fresh: they read the observation and the action, 9 + 8" in run.warm_start.critics_note


def test_a_warm_start_on_the_same_pde_copies_the_critics_and_says_so(runs, tmp_path):
    source = runs["l0-local-td3"]
    config = preset("smoke", "ks", agent="l0-local-td3", init_from=str(source), episodes=8)
    run_dir = train(config, tmp_path / "run")
    record = json.loads((run_dir / "init.json").read_text())
    assert record["trained_on"] == "ks"
    assert record["critics"].startswith("copied from the source run's final checkpoint")
    critic = load_checkpoint(source / "checkpoint.pt")["agent"]["critic"]
    fresh = _Run(config).agent.critic.state_dict()
    for key, value in critic.items():
        torch.testing.assert_close(fresh[key], value, rtol=0, atol=0)


def test_a_local_critic_moves_to_another_size_with_the_law_and_a_global_one_does_not(tmp_path):
    local = {"td3": {"critic": "local", "critic_hidden": [16, 16]}}
    source = train(preset("smoke", "ks", agent="l0-local-td3", episodes=8, **local), tmp_path / "s")
    run = _Run(preset("smoke", "ks-44", agent="l0-local-td3", init_from=str(source), **local))
    assert run.warm_start.critics_note.startswith("copied from the source run's final checkpoint")
    saved = load_checkpoint(source / "checkpoint.pt")["agent"]
    for name in ("critic", "critic_target"):
        copied = getattr(run.agent, name).state_dict()
        for key, value in saved[name].items():
            torch.testing.assert_close(copied[key], value, rtol=0, atol=0)
    global_run = _Run(preset("smoke", "ks-44", agent="l0-local-td3", init_from=str(source)))
    assert (
        global_run.warm_start.critics_note
        == "fresh: the source's critic is local, this run's global"
    )


def test_a_warm_start_is_refused_where_the_law_does_not_fit(runs):
    local, per_actuator = str(runs["l0-local-td3"]), str(runs["l0-poly-td3"])
    with pytest.raises(ValueError, match="init_from: agent 'td3' has no shared law"):
        preset("smoke", "ks", agent="td3", init_from=local)
    cases = [
        ("ks-44", "l0-local-td3", per_actuator, "its l0-poly-td3 law is one per actuator of ks"),
        ("ks-44", "l0-local-td3", local, "the dictionaries differ: degree 3 here, 2 there"),
        ("ks2d", "l0-local-td3", local, r"window_names \['mL1', 'm0', 'mR1'\] here, \['mS'"),
        ("ks", "l0-local-td3", "/nowhere", "init_from '/nowhere': /nowhere is not a run"),
    ]
    for env, agent, source, message in cases:
        degree = {"degree": 2} if "degree" in message else {}
        with pytest.raises(ValueError, match=message):
            _Run(preset("smoke", env, agent=agent, init_from=source, **degree))


def test_an_l0_law_moves_into_a_law_without_gates_as_the_same_function(runs):
    """A TD3 run's L0 law starts a random search (or an L1 run) on another size: its test-time
    coefficients, so the same actions."""
    run, larger, obs = warm_started(runs["l0-local-td3"], "default", "l1-local-ars")
    with torch.no_grad():
        torch.testing.assert_close(run.agent.actor.eval()(obs), larger(obs), rtol=1e-6, atol=1e-7)
    assert run.warm_start.critics_note == "fresh: the source learned with td3"


@pytest.mark.slow
def test_a_2d_law_moves_to_the_larger_lattice_in_evaluate_and_reproduce(tmp_path, capsys):
    """The 8 x 8 shared law on ``ks2d-16x16`` (256 jets, twice the side), zero-shot: through
    ``evaluate --env`` and ``reproduce --transfer``."""
    out = tmp_path / "rt2d"
    args = ["reproduce", "--env", "ks2d-8x8", "--preset", "smoke", "--seeds", "1"]
    args += ["--episodes", "4", "--agents", "l0-local-td3", "--prune", "0"]
    assert main([*args, "--transfer", "ks2d-16x16", "--out", str(out), "--quiet"]) == 0
    rows = list(csv.DictReader(open(out / "transfer.csv")))
    assert {(r["agent"], r["trained_on"], r["env"]) for r in rows} == {
        ("l0-local-td3", "ks2d-8x8", "ks2d-8x8"),
        ("l0-local-td3", "ks2d-8x8", "ks2d-16x16"),
        ("zero-action", "", "ks2d-8x8"),
        ("zero-action", "", "ks2d-16x16"),
    }
    assert "| ks2d-8x8 (64) | ks2d-16x16 (256) |" in (out / "report.md").read_text()
    run = out / "runs" / "ks2d-8x8" / "l0-local-td3" / "seed-1"
    capsys.readouterr()
    assert main(["evaluate", str(run), "--env", "ks2d-16x16", "--n", "1", "--quiet"]) == 0
    assert "trained on ks2d-8x8, evaluated zero-shot on ks2d-16x16" in capsys.readouterr().out
