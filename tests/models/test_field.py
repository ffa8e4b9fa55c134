"""Field models: KS identified from 2,000 control steps in its own terms; a term outside the
library is reported, not fitted; the model is a PDE of the product, and a law learned inside
it controls the true KS."""

import dataclasses

import gymnasium
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env

import sparsepolicy
from sparsepolicy.envs import (
    ConvectionDiffusionReaction,
    KuramotoSivashinsky,
    check_pde,
    pde_entry,
)
from sparsepolicy.envs import registry as registry_module
from sparsepolicy.envs.errors import PDEBlowUp
from sparsepolicy.envs.identified import IdentifiedPDE, field_library
from sparsepolicy.envs.solvers import make_solver
from sparsepolicy.experiments.identify import (
    collect_field_data,
    identify,
    load_model,
    one_step_error,
    register_model,
    save_identification,
)
from sparsepolicy.models import identify_field_model
from sparsepolicy.models.field import own_substeps

#: KS in the library's terms (y_t = -y_xx - y_xxxx - (1/2) (y^2)_x - mu cos(4 pi x / 22) + u).
KS_TERMS = {"y_xx": -1.0, "y_xxxx": -1.0, "(y^2)_x": -0.5, "mu cos(2 pi 2 x / 22)": -1.0}


@pytest.fixture(autouse=True)
def isolated_registry(monkeypatch):
    monkeypatch.setattr(registry_module, "_REGISTRY", dict(registry_module._REGISTRY))


@pytest.fixture(scope="module")
def ks_identification():
    return identify("ks", 2000)


def test_identify_holds_out_an_actuated_episode_of_its_one_recording(ks_identification):
    """One recording of 9 episodes side by side (one warm-up), each at a parameter of its
    own: 8 fit the model (4 uncontrolled, 4 actuated), the last, actuated, measures it, its
    rollouts starting at 8 states along it."""
    (data,), holdout = ks_identification.data, ks_identification.holdout
    assert ks_identification.real_steps == 9 * (2000 // 9)
    assert data.fields.shape[:2] == (223, 8) and holdout.fields.shape[:2] == (223, 1)
    assert np.all(data.actions[:, :4] == 0) and np.all(data.actions[:, 4:] != 0)
    assert np.all(holdout.actions != 0)
    assert len(np.unique(np.concatenate([data.mu, holdout.mu]), axis=0)) == 9  # KS's grid
    pieces = holdout.pieces(8)  # 8 starts of 27 steps (the last 6 steps dropped)
    assert pieces.fields.shape[:2] == (28, 8) and pieces.actions.shape[:2] == (27, 8)
    np.testing.assert_array_equal(pieces.fields[:, 3], holdout.fields[81:109, 0])
    np.testing.assert_array_equal(pieces.actions[:, 3], holdout.actions[81:108, 0])
    np.testing.assert_array_equal(pieces.mu, np.repeat(holdout.mu, 8, axis=0))
    assert set(ks_identification.rollout_errors) == {1, 10, 27}


def test_a_single_fit_episode_is_actuated_so_the_gain_is_seen():
    identification = identify("cdr", 400, num_envs=1)
    assert np.all(identification.data[0].actions != 0)
    assert identification.fit.pde.gain == pytest.approx(1.0, rel=0.02)


def assert_recovered(identification, terms: dict[str, float], smallest_share=0.01) -> None:
    """Every term of ``terms`` and the actuation gain (1) within 2% from at most 2,000 real
    control steps, nothing else, each kept term above ``smallest_share`` of the largest
    contribution, and a held-out one-step error under 1% of the step's change."""
    fit = identification.fit
    assert identification.real_steps <= 2000
    assert set(fit.pde.coefficients) == set(terms), fit.equation()
    for name, value in terms.items():
        assert fit.pde.coefficients[name] == pytest.approx(value, rel=0.02), name
    assert fit.pde.gain == pytest.approx(1.0, rel=0.02)
    assert fit.explained and fit.residual < 0.05
    assert min(fit.contributions.values()) > smallest_share
    assert identification.one_step_error < 0.01


def test_ks_is_recovered_from_2000_control_steps_within_2_percent_and_nothing_else(
    ks_identification,
):
    assert_recovered(ks_identification, KS_TERMS)
    # nonlinear: the exact linear fit leaves most of the step unexplained
    assert not ks_identification.fit.linear


def test_the_model_is_a_pde_of_the_product_and_steps_as_ks_does(ks_identification, tmp_path):
    model = ks_identification.fit.pde
    assert check_pde(model, max_episode_steps=20)  # the checks it passed (it raises otherwise)
    assert model.polynomial_flux == (0.0, 0.0, pytest.approx(0.5, rel=0.02), 0.0)
    # the true KS itself, written as a field model, is exact to the solver's rounding on
    # KS's own sub-steps, and within 1% of the step on the model's 3, the fewest its sub-step
    # control accepts on the data (CNAB2's error: second order, tests/envs/test_ks_physics.py)
    truth = IdentifiedPDE(pde_entry("ks").pde, KS_TERMS, gain=1.0)
    data = collect_field_data("ks", 64, seed=5)
    assert one_step_error(truth, data) < 1e-6
    assert model.solver_substeps == own_substeps(truth, data) == 3
    coarse = IdentifiedPDE(truth.template, KS_TERMS, gain=1.0, substeps=3)
    assert 1e-4 < one_step_error(coarse, data) < 0.01
    # saved and loaded, the same model (and what it cost)
    loaded = load_model(save_identification(ks_identification, tmp_path / "ks-model"))
    assert loaded.to_dict() == model.to_dict() and loaded.name == model.name
    assert loaded.real_steps == ks_identification.real_steps
    # registered, it is a gymnasium env like any PDE's
    env = gymnasium.make(register_model(model, "ks").env_id, max_episode_steps=20)
    check_env(env.unwrapped, skip_render_check=True)


def test_a_model_steps_on_its_own_substeps_and_an_older_file_on_its_template_s():
    model = IdentifiedPDE(pde_entry("ks").pde, KS_TERMS, gain=1.0, substeps=3)
    record = model.to_dict()
    assert make_solver("cnab2", model, model.solvers).substeps == 3
    assert IdentifiedPDE.from_dict(model.template, record).name == model.name
    del record["substeps"]  # a file written before a model had sub-steps of its own
    older = IdentifiedPDE.from_dict(model.template, record)
    assert older.solver_substeps is None and older.name != model.name  # its own transients
    assert make_solver("cnab2", older, older.solvers).substeps == 15


class GradientSquaredKS(KuramotoSivashinsky):
    """KS with ``-(1/2) y_x^2`` added, a term no field library holds."""

    name = "ks-gradient-squared"
    polynomial_flux = None

    def __init__(self):
        super().__init__()
        # a tenth of KS's warm-up: the term shows from the start, and the generic path is slow
        self.timeline = dataclasses.replace(self.timeline, warmup_steps=100)

    def nonlinearity(self, Y, y):
        k = torch.as_tensor(self._k)
        y_x = torch.fft.irfft(1j * k * Y, n=self.grid.n_points)
        return -0.5j * k * torch.fft.rfft(y * y) - 0.5 * torch.fft.rfft(y_x * y_x)


def test_a_term_outside_the_library_is_reported_as_unexplained(tmp_path):
    from sparsepolicy.experiments.config import preset
    from sparsepolicy.experiments.train import train

    sparsepolicy.register_pde("ks-gradient-squared", GradientSquaredKS)
    data = collect_field_data("ks-gradient-squared", 2000)
    fit = identify_field_model(GradientSquaredKS(), data)
    # (its refinement through the model's own step cannot explain it either)
    assert not fit.explained and fit.residual > fit.unexplained_level
    # a run inside such a model says so first (here the model then blows up in its warm-up)
    config = preset("smoke", "ks-gradient-squared", agent="l0-local-model-apg")
    with pytest.warns(UserWarning, match="does not explain its data"):
        with pytest.raises(PDEBlowUp, match="IdentifiedPDE blows up before control starts"):
            train(config, tmp_path / "run")


def test_the_library_names_each_term_once_and_the_model_refuses_others():
    cdr = pde_entry("cdr").pde
    names = [t.name for t in field_library(cdr.grid, cdr.parameters)]
    assert len(names) == len(set(names)) and "nu y_xx" in names and "r" in names
    with pytest.raises(ValueError, match="outside the field library"):
        IdentifiedPDE(pde_entry("ks").pde, {"y_xxxxx": 1.0}, gain=1.0)
    # conservative and reaction terms together: the whole nonlinear term, checked as a PDE
    mixed = IdentifiedPDE(pde_entry("ks").pde, {**KS_TERMS, "y^2": -0.01}, gain=1.0)
    assert mixed.has_nonlinearity and mixed.polynomial_flux is None
    assert check_pde(mixed, max_episode_steps=20)


@pytest.mark.slow  # the default run has it whole in test_step_counts (l0-local-model-apg)
def test_a_law_trained_inside_the_model_controls_the_true_ks(ks_identification, tmp_path):
    from sparsepolicy.experiments.config import preset
    from sparsepolicy.experiments.evaluate import evaluate_run, zero_action_rows
    from sparsepolicy.experiments.train import train

    register_model(ks_identification.fit.pde, "ks")
    config = preset("fast", "ks-model", episodes=24, eval_episodes=4)
    run = train(config, tmp_path / "run")
    rows = evaluate_run(run, which="selected", env="ks")
    learned = np.mean([r["c1"] for r in rows if r["noise"] == 0 and r["set"] != "validation"])
    zero = zero_action_rows(preset("fast", "ks", eval_episodes=4))
    uncontrolled = np.mean([r["c1"] for r in zero if r["noise"] == 0 and r["set"] != "validation"])
    assert learned < 0.2 * uncontrolled, (learned, uncontrolled)


def test_identify_prints_the_model_and_writes_it(tmp_path, capsys):
    from sparsepolicy.cli import main

    argv = ["identify", "--env", "ks", "--substeps", "15", "--out", str(tmp_path / "m")]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert printed.startswith("y_t = -1.00") and "explained" in printed
    assert set(load_model(tmp_path / "m").coefficients) == set(KS_TERMS)
    assert load_model(tmp_path / "m").solver_substeps == 15
    assert "of the step's change, on the model's 15 solver sub-steps" in printed
    for argv, message in [
        (["--steps", "4"], "control_steps must be at least 9, a step for each of the num_envs=8"),
        (["--degree", "0"], "--degree must be in [1, 3]; got 0"),
        (["--substeps", "0"], "--substeps must be 'auto' or an integer in [1, 64]; got 0"),
    ]:
        assert main(["identify", "--env", "ks", *argv]) == 2
        assert message in capsys.readouterr().err
    # an external task has no state: its observation gets a sensor model
    assert main(["identify", "--env", "pendulum_task:pendulum", "--steps", "400"]) == 0
    assert "a sensor model (degree 1, 0 delays, a map per sensor" in capsys.readouterr().out


#: CDR in the library's terms: y_t = nu y_xx - c y_x + r y + u.
CDR_TERMS = {"nu y_xx": 1.0, "c y_x": -1.0, "r y": 1.0}


def test_cdr_is_recovered_from_2000_control_steps_within_2_percent_and_nothing_else():
    """A linear PDE whose control step turns its modes too far for the trapezoid rule (CDR's
    advection): each mode's exact one-step multiplier, fitted per episode, gives the symbol
    ``nu (ik)^2 - c ik + r`` at every parameter, and the symbol gives the terms."""
    identification = identify("cdr", 2000)
    assert_recovered(identification, CDR_TERMS)
    fit = identification.fit
    assert fit.linear and fit.pde.forcing_is_increment  # CDR's actuation, as controlgym's


class ForcedCDR(ConvectionDiffusionReaction):
    """CDR with a parametric forcing, ``0.5 r cos(4 pi x)``, added as CDR adds its actuation
    (an increment per solver step)."""

    name = "cdr-forced"

    def parametric_forcing(self, mu):
        profile = torch.as_tensor(np.fft.rfft(np.cos(4 * np.pi * self.grid.x)))
        return 0.5 * mu[:, 2:3] * profile[None, :]


def test_a_forced_linear_pde_is_read_with_its_forcing():
    sparsepolicy.register_pde("cdr-forced", ForcedCDR)
    fit = identify("cdr-forced", 2000).fit
    forced = {**CDR_TERMS, "r cos(2 pi 2 x / 1)": 0.5}
    assert fit.linear and set(fit.pde.coefficients) == set(forced), fit.equation()
    for name, value in forced.items():
        assert fit.pde.coefficients[name] == pytest.approx(value, rel=0.02), name
