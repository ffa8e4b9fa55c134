"""A bilinear actuation, ``+ u y`` (Fisher-KPP's growth-rate control), against the exact
logistic solution through the environment, on the fused kernel, the torch path and ETDRK4;
the kernel against the torch path on mixed sub-step levels; positivity; the refusals."""

import numpy as np
import pytest
import torch

from sparsepolicy.envs import CNAB2, ETDRK4, Burgers, FisherKPP, PDECheckError, check_pde
from sparsepolicy.envs.core import BatchedControl

FISHER_KPP = FisherKPP()


class UniformFisherKPP(FisherKPP):
    """One actuator acting on the whole domain, a uniform start: the state stays uniform and
    follows the logistic ODE ``y' = r y (1 - y) + a y`` exactly."""

    def __init__(self, y0: float = 0.05):
        super().__init__()
        self.actuators = np.ones((1, self.grid.n_points))
        self.sensor_indices = np.array([0])
        self._y0 = y0

    def initial_condition(self, rng):
        return np.full(self.grid.n_points, self._y0)


class TorchPathFisherKPP(FisherKPP):  # the generic torch path: a flux given as code
    polynomial_flux = None

    def flux(self, y):
        return -(y * y)


class TorchPathUniformFisherKPP(UniformFisherKPP, TorchPathFisherKPP):
    pass


def logistic(y0: float, rate: float, r: float, t: float) -> float:
    """``y' = rate y - r y^2``: ``y(t) = K y0 e^{rate t} / (K + y0 (e^{rate t} - 1))``,
    ``K = rate / r``."""
    K, e = rate / r, np.exp(rate * t)
    return K * y0 * e / (K + y0 * (e - 1.0))


def controlled_logistic_error(pde, solver, action: float) -> float:
    """Relative error of the uniform state after the warm-up and 20 control steps of
    ``action``, against the exact logistic solution (``D = 0.2``, ``r = 0.5``)."""
    D, r = 0.2, 0.5
    control = BatchedControl(pde, solver, 1, mu=(D, r))
    rng = [np.random.default_rng(0)]
    control.reset(np.arange(1), rng)
    timeline = pde.timeline
    y_start = logistic(0.05, r, r, timeline.control_start)  # the uncontrolled warm-up
    for _ in range(20):
        _, _, terminated, _, info = control.step(np.arange(1), np.array([[action]]), rng)
        assert not terminated[0]
    assert np.ptp(info["state"][0]) < 1e-12  # it stays uniform
    expected = logistic(y_start, r + action * pde.action_scale, r, 20 * timeline.control_dt)
    return abs(info["state"][0, 0] / expected - 1.0)


@pytest.mark.parametrize("action", [-1.0, -0.3, 0.6])
def test_a_uniform_population_follows_the_logistic_law_with_the_growth_rate_changed(action):
    pde = UniformFisherKPP()
    assert controlled_logistic_error(pde, ETDRK4(pde), action) < 1e-9
    for pde in (UniformFisherKPP(), TorchPathUniformFisherKPP()):  # fused kernel, torch path
        coarse = controlled_logistic_error(pde, CNAB2(pde), action)
        fine = controlled_logistic_error(pde, CNAB2(pde, substeps=30), action)
        assert coarse < 2e-4
        assert 3.8 < coarse / fine < 4.2  # second order in time (measured 4.00)


def test_the_fused_kernel_with_a_multiplier_equals_the_torch_path_on_mixed_levels():
    fused, generic = CNAB2(FISHER_KPP), CNAB2(FISHER_KPP)
    generic._plan = None  # the torch path with the same flux, so the same sub-step levels
    x = FISHER_KPP.grid.x
    amplitudes = (0.1, 0.5, 200.0, 800.0)  # rows far apart: different sub-step levels
    y0 = np.stack([a * (1.2 + np.sin(x + a)) for a in amplitudes])
    assert len(set(fused.levels(np.abs(y0).max(axis=1)).tolist())) > 1
    mu = torch.tensor([[0.05, 1.2], [0.1, 0.3], [0.5, 0.2], [0.3, 0.9]], dtype=torch.float64)
    rng = np.random.default_rng(1)
    w = torch.as_tensor(rng.uniform(-3, 3, (4, 1)) * (1 + np.cos(x))[None, :])
    L, s, Y0 = (
        FISHER_KPP.linear_symbol(mu),
        FISHER_KPP.flux_scale(mu),
        torch.fft.rfft(torch.as_tensor(y0)),
    )
    zero = torch.zeros_like(Y0)
    _, a = fused.advance(Y0, L, zero, 6, s, w)
    _, b = generic.advance(Y0, L, zero, 6, s, w)
    assert torch.all(torch.isfinite(a))
    assert torch.max(torch.abs(a - b)) <= 1e-10 * max(1.0, float(torch.max(torch.abs(b))))
    _, plain = fused.advance(Y0, L, zero, 6, s)
    assert torch.max(torch.abs(a - plain)) > 1e-3  # the multiplier acts
    # a row's result does not depend on the batch it is computed in
    _, alone = fused.advance(Y0[2:3], L[2:3], zero[2:3], 6, s[2:3], w[2:3])
    assert torch.equal(alone[0], a[2])


def test_a_population_stays_positive_under_any_actions_and_never_blows_up():
    control = BatchedControl(FISHER_KPP, CNAB2(FISHER_KPP), 8)
    rngs = [np.random.default_rng(i) for i in range(8)]
    control.reset(np.arange(8), rngs)
    actions = np.random.default_rng(9)
    for _ in range(FISHER_KPP.timeline.n_control_steps):
        a = actions.choice([-1.0, 1.0], size=(8, FISHER_KPP.n_actuators))  # bang-bang
        _, _, terminated, _, info = control.step(np.arange(8), a, rngs)
        assert not terminated.any()
        assert info["state"].min() > -1e-9  # spectral round-off only
    check_pde(FISHER_KPP)  # every constant action, both signs, at every test point


class AdditiveFisherKPP(FisherKPP):
    actuation = "additive"


def test_an_additive_source_drives_a_population_negative_and_check_pde_names_the_blow_up():
    with pytest.raises(PDECheckError, match="all -1: blows up"):
        check_pde(AdditiveFisherKPP())  # y < 0 makes -r y^2 run away: why the actuation is bilinear


def test_a_bilinear_actuation_is_refused_where_the_solvers_cannot_evaluate_it():
    class BilinearBurgers(Burgers):
        actuation = "bilinear"

    with pytest.raises(ValueError, match="bilinear actuation needs a reaction flux"):
        BilinearBurgers()

    class Sideways(FisherKPP):
        actuation = "multiplicative"

    with pytest.raises(ValueError, match=r"actuation must be one of \['additive', 'bilinear'\]"):
        Sideways()
