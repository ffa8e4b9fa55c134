"""Field models of 2-D flows: 2-D KS on 64 jets identified from 2,000 control steps in its own
terms; the true equation written in the library steps as the solver does; Kolmogorov flow's
departure from its laminar flow, whose advection the trapezoid rule misreads, recovered by
the refinement through the model's own step; the model-based agents on a 2-D PDE."""

import numpy as np
import pytest
import torch
from test_field import assert_recovered

from sparsepolicy.envs import check_pde, pde_entry
from sparsepolicy.envs.identified import IdentifiedPDE, field_library
from sparsepolicy.envs.solvers import make_solver
from sparsepolicy.experiments.identify import (
    collect_field_data,
    identify,
    load_model,
    one_step_error,
    save_identification,
)
from sparsepolicy.models.field import _design, own_substeps

#: 2-D KS in the library's terms: y_t = -lap y - lap^2 y - |grad y|^2 / 2
#: - mu (cos(4 pi x / 22) + cos(4 pi y / 22)) + u, its mean held (ks2d's module docstring).
KS2D_TERMS = {
    "lap y": -1.0,
    "lap^2 y": -1.0,
    "|grad y|^2": -0.5,
    "mu cos(2 pi 2 x / 22)": -1.0,
    "mu cos(2 pi 2 y / 22)": -1.0,
}


@pytest.fixture(scope="module")
def ks2d_identification():
    return identify("ks2d-8x8", 2000)


def test_ks2d_is_recovered_from_2000_control_steps_within_2_percent_and_nothing_else(
    ks2d_identification, tmp_path
):
    # the forcing is small beside the derivatives, 0.5% of lap^2 y's share: the set of
    # terms is what says nothing spurious was kept
    assert_recovered(ks2d_identification, KS2D_TERMS, smallest_share=0.001)
    fit = ks2d_identification.fit
    # the data's mean never moved (mean-zero jets, the mean of |grad y|^2 left out): held
    assert fit.pde.conserves_mean
    # saved and loaded, the same model, its held mean included
    loaded = load_model(save_identification(ks2d_identification, tmp_path / "m"))
    assert loaded.to_dict() == fit.pde.to_dict() and loaded.conserves_mean


def test_the_true_2d_ks_written_in_the_library_steps_as_the_solver_does():
    template = pde_entry("ks2d-8x8").pde
    truth = IdentifiedPDE(template, KS2D_TERMS, gain=1.0, conserves_mean=True)
    assert check_pde(truth, max_episode_steps=10)
    data = collect_field_data("ks2d-8x8", 64, seed=5)
    assert one_step_error(truth, data) < 1e-6
    # on the fewest sub-steps the control accepts on the data (not the solver's 15), within
    # 1% of the step
    substeps = own_substeps(truth, data)
    assert substeps < 15
    coarse = IdentifiedPDE(template, KS2D_TERMS, gain=1.0, conserves_mean=True, substeps=substeps)
    assert one_step_error(coarse, data) < 0.01
    # without the held mean, the mean of |grad y|^2 moves the mean: no longer the flow
    drifting = IdentifiedPDE(template, KS2D_TERMS, gain=1.0)
    assert one_step_error(drifting, data) > 1e-3


def test_the_fit_s_rows_are_the_trapezoid_rule_on_each_transition():
    """The design computes each distinct state once (a transition's next state is the next
    one's state within an episode); its rows are the trapezoid rule's, term by term."""
    template = pde_entry("ks2d-8x8").pde
    grid, dt = template.grid, template.timeline.control_dt
    data = collect_field_data("ks2d-8x8", 64, seed=5)
    shared = np.concatenate([data.states, data.next_states])
    assert len(np.unique(shared, axis=0)) < 2 * len(data)  # the states it computes once
    terms = field_library(grid, template.parameters)
    modes = np.arange(1, 60)
    X, b = _design(template, data, terms, modes)
    y0, y1, mu = (torch.as_tensor(a) for a in (data.states, data.next_states, data.mu))
    Y0, Y1 = grid.forward(y0), grid.forward(y1)
    weight = 1.0 / np.sqrt(np.mean(np.abs(Y0[:, modes].numpy()) ** 2, axis=0))

    def rows(values: np.ndarray) -> np.ndarray:
        flat = (values * weight).ravel()
        return np.concatenate([flat.real, flat.imag])

    for j, term in enumerate(terms):
        both = term.spectrum(grid, Y0, y0, mu) + term.spectrum(grid, Y1, y1, mu)
        expected = rows(0.5 * dt * both[:, modes].numpy())
        np.testing.assert_allclose(X[:, j], expected, rtol=1e-10, atol=1e-12, err_msg=term.name)
    np.testing.assert_allclose(b, rows((Y1 - Y0)[:, modes].numpy()), rtol=1e-10, atol=1e-12)


def test_the_2d_library_has_the_isotropic_operators_and_both_axes_of_forcing():
    grid = pde_entry("ks2d").pde.grid
    names = [t.name for t in field_library(grid, pde_entry("ks2d").pde.parameters)]
    assert len(names) == len(set(names))
    for name in ("lap y", "mu lap^2 y", "y_y", "|grad y|^2", "y^2", "mu sin(2 pi 3 y / 22)"):
        assert name in names, name
    assert "y_xx" not in names and "(y^2)_x" not in names
    # a term computed on the grid is the whole nonlinear term, never a pointwise flux
    for name in ("J(psi, y)", "sin(4 y) psi_x", "|grad y|^2"):
        model = IdentifiedPDE(pde_entry("kolmogorov").pde, {name: -1.0}, gain=1.0)
        assert model.has_nonlinearity and model.polynomial_flux is None, name


#: Kolmogorov flow's departure from its laminar flow sin(4 y) in the library's terms: viscous,
#: advected by the laminar flow, advecting its vorticity -4 cos(4 y), and by itself.
KOLMOGOROV_TERMS = {
    "(1/Re) lap y": 1.0,
    "sin(4 y) y_x": -1.0,
    "sin(4 y) psi_x": 16.0,
    "J(psi, y)": -1.0,
}


def sub_steps_taken(model: IdentifiedPDE, data, substeps: int) -> int:
    """The solver sub-steps ``model`` on ``substeps`` per solver step takes over one solver
    step from each of ``data``'s states, its sub-step control's refinements counted."""
    trial = IdentifiedPDE.from_dict(model.template, {**model.to_dict(), "substeps": substeps})
    solver = make_solver(trial.default_solver, trial, trial.solvers)
    y = torch.as_tensor(data.states)
    return int(np.sum(substeps * 2 ** solver.levels(solver.peaks(trial.grid.forward(y), y))))


def test_the_true_kolmogorov_flow_in_the_library_carries_a_state_at_the_flow_s_own_speed():
    # the step control bounds the speed |U_L + u| of the total flow, not |U_L| + |u|: the
    # laminar flow and the departure's velocity add as vectors, point by point
    template = pde_entry("kolmogorov-8x8").pde
    truth = IdentifiedPDE(template, KOLMOGOROV_TERMS, gain=1.0)
    data = collect_field_data("kolmogorov-8x8", 64, seed=5)
    y = torch.as_tensor(data.states)
    Y = template.grid.forward(y)
    torch.testing.assert_close(
        truth.advection_speed(Y, y), template.advection_speed(Y, y), rtol=1e-12, atol=1e-12
    )
    # so its sub-step control refines the steps the flow's refines, and it steps as the flow
    assert one_step_error(truth, data) < 1e-6


def test_kolmogorov_flow_is_recovered_through_the_model_s_own_step():
    # advected at speed 1 by the laminar flow, a mode of |k| = 4 turns by a radian in one
    # control step: the trapezoid rule misreads every coefficient by 13%, and the fit is
    # refined through the model's own step
    identification = identify("kolmogorov-8x8", 2000)
    assert_recovered(identification, KOLMOGOROV_TERMS)
    assert identification.fit.refined
    # its turbulent states need more than the flow's 15 sub-steps, and get them from the
    # sub-step control at any count: the model takes the count of the fewest in all
    model = identification.fit.pde
    assert model.solver_substeps < 15
    data = collect_field_data("kolmogorov-8x8", 64, seed=5)
    taken = {s: sub_steps_taken(model, data, s) for s in (model.solver_substeps, 15)}
    assert taken[model.solver_substeps] < taken[15]
    assert "then refined through the model's own control step" in identification.report()


def test_the_model_based_agents_learn_inside_a_2d_field_model(tmp_path):
    from sparsepolicy.experiments.config import preset
    from sparsepolicy.experiments.runs import CsvLog
    from sparsepolicy.experiments.train import train

    fields = dict(agent="l0-local-model-apg", model_real_steps=800)
    run = train(preset("smoke", "ks2d", **fields), tmp_path / "run")
    rows = CsvLog(run / "metrics.csv", []).read()
    assert {int(r["real_steps"]) for r in rows} == {792}  # the identification's, no more
    assert int(rows[-1]["model_steps"]) > 0
