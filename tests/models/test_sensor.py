"""Sensor models: an external task's observation identified from its transitions (known
answers on linear tasks, shared and per-sensor), the model as a differentiable task (its torch
step is its env's), and a law trained inside it, scored on the true task."""

import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env

import sparsepolicy
from sparsepolicy.envs import TaskEnv, make_vec, pde_entry
from sparsepolicy.envs import registry as registry_module
from sparsepolicy.experiments.identify import (
    collect_sensor_data,
    identify,
    load_model,
    register_model,
    save_identification,
)
from sparsepolicy.models import SensorModelTask
from task_envs import drift_task, ring_task


@pytest.fixture(autouse=True)
def isolated_registry(monkeypatch):
    monkeypatch.setattr(registry_module, "_REGISTRY", dict(registry_module._REGISTRY))
    sparsepolicy.register_pde("drift", drift_task())
    sparsepolicy.register_pde("ring", ring_task())


#: What an identification from 448 steps spends: 8 episodes of 49 fit, a ninth is held out.
IDENTIFIED = 9 * (448 // 9)


def ring_config(preset_name: str, agent: str, **fields):
    """A model-based run on the ring: its model from 448 real steps, of degree 2 (the ring's
    growth is a product of the parameter and the state)."""
    from sparsepolicy.experiments.config import preset

    return preset(preset_name, "ring", agent=agent, model_real_steps=448, model_degree=2, **fields)


def terms(model, output: int = 0) -> dict[str, float]:
    names = model.library.feature_names()
    column = model.coefficients[:, output]
    return {names[f]: float(column[f]) for f in np.flatnonzero(column)}


def test_a_linear_task_is_read_exactly_per_sensor_with_its_costs():
    """Drift: ``x1' = (1 + 0.1 k) x1 + 0.5 u`` with ``u = 2 a`` (the box [-2, 2]),
    ``x2' = 0.5 x2``; ``c1 = x . x``, ``c2 = u^2 = 4 a^2``. No layout: a map per sensor. (The
    env reads its state out as float32: that rounding is all the error there is.)"""
    identification = identify("drift", 448, degree=2)
    model = identification.model.model
    assert not model.shared
    assert terms(model, 0) == pytest.approx({"m1 k": 0.1, "a1": 1.0}, abs=1e-4)
    assert terms(model, 1) == pytest.approx({"m2": -0.5}, abs=1e-4)
    c1, c2 = model.cost_coefficients.T
    assert c1 == pytest.approx([0, 1, 1, 0], abs=1e-4)
    assert c2 == pytest.approx([0, 0, 0, 4], abs=1e-4)
    assert identification.one_step_error < 1e-4
    assert max(identification.rollout_errors.values()) < 1e-4
    assert identification.real_steps == IDENTIFIED


def test_a_task_with_a_layout_gets_one_map_shared_by_its_sensors():
    """Ring: ``x_j' - x_j = 0.2 x_{j-1} - 0.4 x_j + 0.2 x_{j+1} + 0.05 g x_j + 0.3 a_j``, the
    same at every cell: one map, in the window's own names."""
    identification = identify("ring", 448, degree=2)
    model = identification.model.model
    assert model.shared and model.window_names == ("mL1", "m0", "mR1")
    expected = {"mL1": 0.2, "m0": -0.4, "mR1": 0.2, "m0 g": 0.05, "a_m0": 0.3}
    assert terms(model) == pytest.approx(expected, abs=1e-4)
    assert model.equations()[0].startswith("m0' - m0 = -0.4 m0")
    assert identification.one_step_error < 1e-4
    report = identification.report()
    assert "one map shared by the 6 sensors, on the window (mL1, m0, mR1)" in report


def test_the_cost_model_is_bounded_below():
    """Nonnegative weights: however far a law drives the model, its cost never drops below
    the smallest cost the data saw (here 0)."""
    model = identify("ring", 448, degree=2).model.model
    assert np.all(model.cost_coefficients >= 0)
    far = torch.full((3, 6), 1e3, dtype=torch.float64)
    c1, _ = model.costs(far, torch.zeros(3, 6, dtype=torch.float64), torch.ones(3, 1))
    assert torch.all(c1 > 1e5)


def test_the_model_is_a_task_whose_torch_step_is_its_env_step(tmp_path):
    """check_env passes; the differentiable control (what APG steps) gives the vector env's
    observations and rewards along an episode; the saved model loads to the same."""
    identification = identify("ring", 448, degree=2)
    task = identification.model
    assert isinstance(task, SensorModelTask) and task.real_steps == IDENTIFIED
    check_env(TaskEnv(task), skip_render_check=True)
    loaded = load_model(save_identification(identification, tmp_path / "m"))
    assert isinstance(loaded, SensorModelTask)
    np.testing.assert_array_equal(loaded.model.coefficients, task.model.coefficients)
    entry = register_model(loaded, "ring", "ring-model")
    vec = make_vec(entry.env_id, 4, autoreset_mode="Disabled", max_episode_steps=10)
    control = entry.pde.control()
    mu = np.array([[0.5], [1.0], [1.5], [2.0]])
    state, parameters = control.begin(vec, 7, mu)
    obs, _ = vec.reset(seed=7, options={"mu": mu})
    rng = np.random.default_rng(0)
    for _ in range(10):
        np.testing.assert_allclose(control.observe(state, parameters).numpy(), obs, atol=1e-6)
        action = rng.uniform(-1, 1, (4, 6)).astype(np.float32)
        result = control.step(state, torch.as_tensor(action), parameters)
        obs, reward, *_ = vec.step(action)
        np.testing.assert_allclose(result.reward.numpy(), reward, rtol=1e-6, atol=1e-6)
        state = result.state  # the env's own float64 state, which it reads out as float32


def test_a_law_trained_inside_the_sensor_model_controls_the_true_task(tmp_path):
    """l0-local-model-apg on a task: the model costs real steps, the law learns inside it
    (model steps), and its test sets are scored on the true task, far below the zero action."""
    from sparsepolicy.experiments.config import preset
    from sparsepolicy.experiments.evaluate import evaluate_run, zero_action_rows
    from sparsepolicy.experiments.runs import CsvLog
    from sparsepolicy.experiments.train import train

    config = ring_config("default", "l0-local-model-apg", eval_episodes=4)
    run = train(config, tmp_path / "run")
    rows = CsvLog(run / "metrics.csv", []).read()
    assert {int(r["real_steps"]) for r in rows} == {IDENTIFIED}
    assert int(rows[-1]["model_steps"]) > 0
    scored = evaluate_run(run, which="selected", env="ring")
    logged = [r for r in CsvLog(run / "eval.csv", []).read() if r["set"] != "validation"]
    tested = [r for r in scored if r["set"] != "validation"]
    assert [float(r["c1"]) for r in logged] == pytest.approx([r["c1"] for r in tested])
    zero = zero_action_rows(preset("default", "ring", eval_episodes=4))
    uncontrolled = np.mean([r["c1"] for r in zero if r["set"] != "validation"])
    learned = np.mean([r["c1"] for r in tested])
    assert learned < 0.2 * uncontrolled, (learned, uncontrolled)


def test_gradients_still_need_a_model_or_a_differentiable_task(tmp_path):
    from sparsepolicy.experiments.config import preset
    from sparsepolicy.experiments.train import train

    with pytest.raises(ValueError, match="analytic gradients needs the product's own solver"):
        train(preset("default", "ring", agent="l0-local-apg"), tmp_path / "run")
    assert not (tmp_path / "run").exists()


def test_collected_data_keep_each_episode_s_start_and_count_every_step():
    data = collect_sensor_data("ring", 80, num_envs=4)
    assert len(data) == 80 and data.starts.shape == (4, 6)
    assert pde_entry("ring").is_task


def test_a_refit_runs_the_law_on_the_true_task_and_a_resumed_run_refits_as_the_first(tmp_path):
    """model_refits=1 of 4 rounds: before round 3 the law runs 448 real steps, the model is
    refitted on both recordings and written under models/refit-1; the count of real steps
    grows by them there. Stopped after the refit's round and resumed, the run reads the
    refit's data back and ends byte-identical."""
    from sparsepolicy.experiments.identify import load_model
    from sparsepolicy.experiments.runs import CsvLog
    from sparsepolicy.experiments.train import train

    config = ring_config(
        "default",
        "l0-local-model-apg",
        model_refits=1,
        model_refit_steps=448,
        checkpoint_every=18,
        eval_episodes=2,
    )
    assert config.refit_rounds == (2,)
    whole = train(config, tmp_path / "whole")
    rows = CsvLog(whole / "metrics.csv", []).read()
    refitted = IDENTIFIED + 448  # a refit's recording spends all its steps
    assert [int(r["real_steps"]) for r in rows] == [IDENTIFIED, IDENTIFIED, refitted, refitted]
    refit = whole / "models" / "refit-1"
    assert (refit / "data.npz").exists()
    assert load_model(refit).real_steps == refitted == load_model(whole).real_steps
    part = tmp_path / "part"
    train(config, part, stop_after_rounds=3)
    train(config, part, resume=True)
    for name in ("metrics.csv", "eval.csv"):
        assert (part / name).read_text() == (whole / name).read_text(), name


def test_refits_need_a_model_and_a_round_after_each():
    from sparsepolicy.experiments.config import preset

    with pytest.raises(ValueError, match="model_refits: agent 'l0-local-td3' learns on the true"):
        preset("default", "ring", agent="l0-local-td3", model_refits=1)
    with pytest.raises(ValueError, match=r"model_refits must leave a round .* at most 3"):
        preset("default", "ring", agent="l0-local-model-apg", model_refits=4)


def test_a_hidden_state_needs_the_delays():
    """Only x1 of an oscillator is observed: without its past the one-step map cannot know
    x2 (an error of the order of the change); one delay makes it exact but for each
    episode's first step, padded with the first observation (the held-out episodes are 25
    steps: that step is most of what is left)."""
    from task_envs import hidden_oscillator_task

    sparsepolicy.register_pde("oscillator", hidden_oscillator_task())
    blind = identify("oscillator", 1600, degree=2, delays=0)
    delayed = identify("oscillator", 1600, degree=2, delays=1)
    assert blind.one_step_error > 0.5
    assert delayed.one_step_error < 0.2 * blind.one_step_error
    assert delayed.model.model.input_names == ("m1", "a1", "m1_1", "a1_1", "g")
    model = delayed.model.model
    names = model.library.feature_names()
    fitted = dict(zip(names, model.coefficients[:, 0], strict=True))
    assert fitted["m1"] == pytest.approx(1.0, abs=0.02)
    assert fitted["m1_1"] + fitted.get("m1_1 g", 0) == pytest.approx(-1.011, abs=0.02)


def test_dyna_adds_the_model_s_episodes_to_the_replay_and_counts_them_apart(tmp_path):
    """l0-local-dyna-td3 learns on the true task: after each real round past the warm-up,
    dyna_ratio rounds of model episodes go into its replay, with their updates. Real steps:
    the model's cost, then the real rounds; model steps: the imagined ones. A stopped and
    resumed run ends byte-identical."""
    from sparsepolicy.experiments.runs import CsvLog
    from sparsepolicy.experiments.train import train

    config = ring_config(
        "smoke",
        "l0-local-dyna-td3",
        dyna_ratio=2,
        episodes=24,
        warmup_episodes=8,
        num_envs=8,
        checkpoint_every=8,
        eval_every=0,
    )
    whole = train(config, tmp_path / "whole")
    rows = CsvLog(whole / "metrics.csv", []).read()
    episode = 40  # the ring's control steps per episode
    assert [int(r["real_steps"]) for r in rows] == [IDENTIFIED + k * 8 * episode for k in (1, 2, 3)]
    assert [int(r["model_steps"]) for r in rows] == [0, 2 * 8 * episode, 4 * 8 * episode]
    # every episode, real or imagined, brings its updates: 10 per episode in the smoke preset
    assert [int(r["updates"]) for r in rows] == [0, 3 * 8 * 10, 6 * 8 * 10]
    part = tmp_path / "part"
    train(config, part, stop_after_rounds=2)
    train(config, part, resume=True)
    assert (part / "metrics.csv").read_text() == (whole / "metrics.csv").read_text()


def test_dyna_ratio_belongs_to_the_dyna_agents():
    from sparsepolicy.experiments.config import preset

    with pytest.raises(ValueError, match="dyna_ratio must be >= 1 for a Dyna agent"):
        preset("default", "ring", agent="l0-local-td3", dyna_ratio=2)
    with pytest.raises(ValueError, match="dyna_ratio must be >= 1 for a Dyna agent"):
        preset("default", "ring", agent="l0-local-dyna-td3", dyna_ratio=0)
