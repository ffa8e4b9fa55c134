"""Hard-concrete gates: sampled law, its atoms, the expected L0 and the test-time gates."""

import math

import numpy as np
import pytest
import torch
from scipy import stats
from scipy.special import expit, logit

from sparsepolicy.policies import LOG_ALPHA_BOUNDS, HardConcreteGate

BETA, GAMMA, ZETA = 2 / 3, -0.1, 1.1


def stretched_cdf(t, log_alpha, beta=BETA):
    """Analytic CDF of s (zeta - gamma) + gamma, s the binary concrete, on (gamma, zeta)."""
    return expit(beta * logit((np.asarray(t) - GAMMA) / (ZETA - GAMMA)) - log_alpha)


def draw(log_alpha: float, n: int = 200_000, seed: int = 0) -> np.ndarray:
    gate = HardConcreteGate(n).train()
    with torch.no_grad():
        gate.log_alpha.fill_(log_alpha)
    torch.manual_seed(seed)
    return gate().detach().double().numpy()


@pytest.mark.parametrize("log_alpha", [-1.0, 0.3, 1.5])
def test_sampled_gates_follow_the_hard_concrete_law(log_alpha):
    z = draw(log_alpha)
    n = len(z)
    p0 = stretched_cdf(0.0, log_alpha)  # the atom at 0: the stretched variable is below 0
    p1 = 1 - stretched_cdf(1.0, log_alpha)  # the atom at 1
    assert 0.01 < p0 < 0.99 and 0.01 < p1 < 0.99  # both atoms are really there
    for observed, p in ((np.mean(z == 0), p0), (np.mean(z == 1), p1)):
        assert abs(observed - p) < 5 * math.sqrt(p * (1 - p) / n)
    interior = z[(z > 0) & (z < 1)]

    def conditional_cdf(t, beta=BETA):
        lo, hi = stretched_cdf(0.0, log_alpha, beta), stretched_cdf(1.0, log_alpha, beta)
        return (stretched_cdf(t, log_alpha, beta) - lo) / (hi - lo)

    assert stats.kstest(interior, conditional_cdf).pvalue > 1e-3
    # The test has power: a concrete of another temperature is rejected on the same samples.
    assert stats.kstest(interior, lambda t: conditional_cdf(t, beta=1.0)).pvalue < 1e-6


def test_expected_l0_is_the_nonzero_probability():
    gate = HardConcreteGate((40, 3)).train()
    with torch.no_grad():
        gate.log_alpha.copy_(torch.linspace(-4, 4, 120).reshape(40, 3))
    log_alpha = gate.log_alpha.detach().double().numpy()
    analytic = 1 - stretched_cdf(0.0, log_alpha)  # P(z != 0) from the CDF
    np.testing.assert_allclose(gate.keep_probability().detach().numpy(), analytic, rtol=1e-5)
    assert gate.expected_l0().item() == pytest.approx(analytic.sum(), rel=1e-5)
    # ... and it is what the sampler does: the mean count of nonzero gates.
    torch.manual_seed(3)
    with torch.no_grad():
        counts = [(gate() != 0).sum().item() for _ in range(2000)]
    assert np.mean(counts) == pytest.approx(analytic.sum(), rel=0.01)


def test_initial_keep_probability():
    gate = HardConcreteGate(100_000, init_keep=0.8).train()
    assert torch.allclose(gate.keep_probability(), torch.tensor(0.8))
    torch.manual_seed(0)
    assert (gate() != 0).float().mean().item() == pytest.approx(0.8, abs=0.005)
    assert gate.expected_l0().item() == pytest.approx(0.8 * 100_000, rel=1e-5)


def test_eval_gates_are_deterministic():
    gate = HardConcreteGate(5).eval()
    with torch.no_grad():
        gate.log_alpha.copy_(torch.tensor([-4.0, -2.5, 0.0, 2.5, 4.0]))
    z = gate()
    assert torch.equal(z, gate())
    expected = np.clip(expit(gate.log_alpha.detach().numpy()) * (ZETA - GAMMA) + GAMMA, 0, 1)
    np.testing.assert_allclose(z.detach().numpy(), expected, rtol=1e-6)
    assert z[0].item() == 0.0 and z[1].item() == 0.0 and z[3].item() == 1.0 and z[4].item() == 1.0
    assert gate.zero_mask().tolist() == [True, True, False, False, False]


def test_training_gates_are_random_and_differentiable():
    gate = HardConcreteGate(50).train()
    torch.manual_seed(0)
    first, second = gate(), gate()
    assert not torch.equal(first, second)
    first.sum().backward()
    assert gate.log_alpha.grad.abs().sum() > 0


def test_log_alpha_is_projected_and_can_come_back():
    lo, hi = LOG_ALPHA_BOUNDS
    gate = HardConcreteGate(2).train()
    with torch.no_grad():
        gate.log_alpha.copy_(torch.tensor([-50.0, 50.0]))
    keep = gate.keep_probability()
    assert gate.log_alpha.tolist() == pytest.approx([lo, hi])
    # The penalty's gradient is still there at the bound: a task that wants the gate back gets it.
    (-keep[0]).backward()
    optimizer = torch.optim.SGD(gate.parameters(), lr=10.0)
    optimizer.step()
    assert gate.log_alpha[0].item() > lo


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"init_keep": 0.0}, "init_keep"),
        ({"init_keep": 1.0}, "init_keep"),
        ({"init_keep": 0.9999}, "init_keep"),  # beyond what the log_alpha bounds allow
        ({"beta": 0.0}, "beta"),
        ({"gamma": 0.0}, "gamma"),
        ({"zeta": 1.0}, "zeta"),
        ({"log_alpha_bounds": (1.0, -1.0)}, "log_alpha_bounds"),
    ],
)
def test_argument_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        HardConcreteGate(3, **kwargs)


def test_shape_validation():
    with pytest.raises(ValueError, match="shape"):
        HardConcreteGate((3, 0))


def test_the_gap_a_settling_schedule_closes():
    """At log_alpha = -2.4 the test-time gate is exactly 0 and a training sample is nonzero
    three times in ten; settled halfway, a training gate is the mean of a sample and the
    test-time gate; settled, it is the test-time gate, with its gradient."""
    gate = HardConcreteGate(20_000).train()
    with torch.no_grad():
        gate.log_alpha.fill_(-2.4)
    assert gate.deterministic().max().item() == 0.0
    torch.manual_seed(0)
    assert (gate() != 0).float().mean().item() == pytest.approx(0.31, abs=0.01)
    gate.settle(0.5)
    torch.manual_seed(1)
    half = gate()
    torch.manual_seed(1)
    torch.testing.assert_close(half, 0.5 * gate.sample() + 0.5 * gate.deterministic())
    with torch.no_grad():
        gate.log_alpha.fill_(0.3)  # inside the deterministic gate's slope
    gate.settle(1.0)
    assert torch.equal(gate(), gate.eval().deterministic())
    gate.train()().sum().backward()
    assert gate.log_alpha.grad.abs().min() > 0
    assert "settling" not in gate.state_dict()  # a schedule's state, set by the run
    with pytest.raises(ValueError, match=r"settling fraction must be in \[0, 1\], got 1.5"):
        gate.settle(1.5)
