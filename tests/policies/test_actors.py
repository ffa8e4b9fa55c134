"""The actor contract, tested for every registered actor, and the sparse actor's specifics."""

import json

import pytest
import torch
from layouts import ring_layout

from sparsepolicy.policies import (
    ACTORS,
    LocalPolynomialActor,
    MLPActor,
    PolynomialLibrary,
    SparsePolynomialActor,
    make_actor,
)

KS_NAMES = [f"m{i}" for i in range(1, 9)] + ["mu"]


@pytest.fixture(params=sorted(ACTORS))
def actor(request):
    torch.manual_seed(0)
    layout = ring_layout(8) if request.param == "local_polynomial" else {}
    # nn.Linear-like init so that every coefficient is nonzero (the contract, not the init)
    return make_actor(
        request.param, obs_dim=9, act_dim=8, action_scale=0.25, init_bound=None, **layout
    )


def test_forward_shape_and_range(actor):
    obs = 3 * torch.randn(64, 9)
    action = actor(obs)
    assert action.shape == (64, 8)
    assert action.abs().max() <= 0.25
    assert actor(obs[0]).shape == (8,)


def _penalised(kind: str, sparsity: str, weight: float):
    torch.manual_seed(0)
    layout = ring_layout(8) if kind == "local_polynomial" else {}
    weights = {"l0_penalty": weight, "l1_penalty": weight}
    return make_actor(kind, obs_dim=9, act_dim=8, sparsity=sparsity, **weights, **layout)


@pytest.mark.parametrize("sparsity", ["l0", "l1"])
@pytest.mark.parametrize("kind", ["sparse_polynomial", "local_polynomial"])
def test_regularization_loss_is_the_weighted_penalty_of_the_parameters(kind, sparsity):
    """Not a constant: linear in the penalty weight, with a gradient on the parameters it
    penalises (the gates' ``log_alpha`` under L0, ``Xi`` under L1), and 0 once pruned."""
    actor = _penalised(kind, sparsity, 1e-3)
    loss = actor.regularization_loss()
    assert isinstance(loss, torch.Tensor) and loss.shape == () and loss.item() > 0
    torch.testing.assert_close(_penalised(kind, sparsity, 3e-3).regularization_loss(), 3 * loss)
    penalised = actor.dictionary.gate.log_alpha if sparsity == "l0" else actor.dictionary.xi
    (grad,) = torch.autograd.grad(loss, [penalised])
    assert grad.abs().min() > 0  # every coefficient's penalty moves with its own parameter
    (actor(torch.randn(4, 9)).sum() + actor.regularization_loss()).backward()  # joins as is
    actor.fix_mask(torch.ones_like(actor.dictionary.xi, dtype=torch.bool))
    assert actor.regularization_loss().item() == 0.0 and not actor.regularization_loss().grad_fn


@pytest.mark.parametrize("kind", ["sparse_polynomial", "local_polynomial"])
def test_no_sparsity_means_no_penalty(kind):
    for actor in (_penalised(kind, "none", 1e-3), MLPActor(9, 8)):
        loss = actor.regularization_loss()
        assert loss.shape == () and loss.item() == 0.0
        (actor(torch.randn(4, 9)).sum() + loss).backward()  # joins the actor loss as is


def test_active_terms_count(actor):
    terms = actor.active_terms()
    assert terms.count > 0
    if terms.mask is not None:
        assert terms.mask.dtype == torch.bool and int(terms.mask.sum()) == terms.count


def test_config_rebuilds_the_actor(actor):
    kind = type(actor).kind
    config = json.loads(json.dumps(actor.config()))
    rebuilt = make_actor(kind, **config)
    rebuilt.load_state_dict(actor.state_dict())
    actor.eval()
    rebuilt.eval()
    obs = torch.randn(16, 9)
    assert torch.equal(rebuilt(obs), actor(obs))
    assert rebuilt.config() == actor.config()


def test_registry():
    assert ACTORS == {
        "mlp": MLPActor,
        "sparse_polynomial": SparsePolynomialActor,
        "local_polynomial": LocalPolynomialActor,
    }
    with pytest.raises(ValueError, match="actor name"):
        make_actor("transformer", obs_dim=2, act_dim=1)


def test_mlp_is_td3s_actor():
    actor = MLPActor(9, 8)
    linear = [m for m in actor.net if isinstance(m, torch.nn.Linear)]
    assert [(m.in_features, m.out_features) for m in linear] == [(9, 256), (256, 256), (256, 8)]
    assert actor.regularization_loss().item() == 0.0
    assert actor.active_terms() == (sum(p.numel() for p in actor.parameters()), None)


def test_sparse_actor_penalties_at_init():
    torch.manual_seed(0)
    library = PolynomialLibrary(9, 3, KS_NAMES)
    l0 = SparsePolynomialActor(9, 8, library, sparsity="l0")
    # lambda * E[L0] = 5e-4 * 0.8 * 1760 at the initial keep probability.
    assert l0.regularization_loss().item() == pytest.approx(5e-4 * 0.8 * 1760, rel=1e-5)
    # the default init starts near the zero action, every coefficient active
    assert l0.active_terms().count == 1760 and l0.dictionary.xi.abs().max() <= 1e-3
    assert l0.eval()(torch.randn(256, 9)).abs().mean() < 0.02
    dense = SparsePolynomialActor(9, 8, library, sparsity="l0", init_bound=None)
    assert dense.active_terms().count == 1760
    bound = 1 / 220**0.5
    assert 0.9 * bound < dense.dictionary.xi.abs().max() <= bound
    l1 = SparsePolynomialActor(9, 8, library, sparsity="l1", init_bound=None)
    assert l1.regularization_loss().item() == pytest.approx(
        5e-3 * l1.dictionary.xi.abs().sum().item(), rel=1e-6
    )
    none = SparsePolynomialActor(9, 8, library, sparsity="none")
    assert none.regularization_loss().item() == 0.0


def test_l0_gates_sampled_in_training_and_fixed_in_eval():
    torch.manual_seed(0)
    actor = SparsePolynomialActor(3, 2, PolynomialLibrary(3, 2), init_bound=None)
    obs = torch.randn(8, 3)
    assert not torch.equal(actor(obs), actor(obs))
    actor.eval()
    assert torch.equal(actor(obs), actor(obs))


def test_pruned_gates_are_inactive_terms():
    actor = SparsePolynomialActor(3, 2, PolynomialLibrary(3, 2), sparsity="l0", init_bound=0.1)
    with torch.no_grad():
        actor.dictionary.gate.log_alpha[:4, 0] = -10.0  # projected to the lower bound: z = 0
    terms = actor.active_terms()
    assert terms.count == 20 - 4
    assert not terms.mask[:4, 0].any() and terms.mask[4:, 0].all()


def test_l1_counts_every_nonzero_coefficient_the_policy_uses():
    actor = SparsePolynomialActor(3, 1, PolynomialLibrary(3, 1), sparsity="l1")
    with torch.no_grad():
        actor.dictionary.xi.copy_(torch.tensor([[0.5], [0.005], [-0.02], [0.0]]))
    assert actor.active_terms().count == 3  # no display threshold: 0.005 acts on the output


def test_gradients_reach_coefficients_and_gates():
    actor = SparsePolynomialActor(3, 2, PolynomialLibrary(3, 2), init_bound=0.1).double()
    obs = torch.randn(8, 3, dtype=torch.float64)
    (actor(obs).square().mean() + actor.regularization_loss()).backward()
    assert actor.dictionary.xi.grad.abs().sum() > 0
    assert actor.dictionary.gate.log_alpha.grad.abs().sum() > 0


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"sparsity": "l2"}, "sparsity"),
        ({"l0_penalty": -1.0}, "l0_penalty"),
        ({"l1_penalty": float("nan")}, "l1_penalty"),
        ({"action_scale": 0.0}, "action_scale"),
        ({"init_bound": -1.0}, "init_bound"),
        ({"act_dim": 0}, "act_dim"),
        ({"library": PolynomialLibrary(4, 2)}, "obs_dim"),
    ],
)
def test_argument_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SparsePolynomialActor(**{"obs_dim": 3, "act_dim": 2, **kwargs})


def test_mlp_output_init_and_input_normalization():
    torch.manual_seed(0)
    actor = MLPActor(3, 2, normalize_inputs=True, init_bound=3e-3)
    output = actor.net[-1]
    assert output.weight.abs().max() <= 3e-3 and torch.equal(output.bias, torch.zeros(2))
    assert actor(torch.randn(256, 3)).abs().max() < 0.05  # near-zero first actions
    obs = 5 + 10 * torch.randn(256, 3)
    before = actor(obs)
    actor.net[0].fit(obs)
    after = actor(obs)
    assert not torch.allclose(before, after)
    # the fitted statistics are buffers: part of the state, not trained
    assert {"net.0.mean", "net.0.std"} <= set(actor.state_dict())
    assert sum(p.numel() for p in actor.parameters()) == actor.active_terms().count
    rebuilt = make_actor("mlp", **actor.config())
    rebuilt.load_state_dict(actor.state_dict())
    torch.testing.assert_close(rebuilt(obs), after)
    with pytest.raises(ValueError, match="init_bound"):
        MLPActor(3, 2, init_bound=-1.0)


def test_wrong_observation_shape():
    for actor in (SparsePolynomialActor(3, 2), MLPActor(3, 2)):
        with pytest.raises(ValueError, match="3"):
            actor(torch.randn(4, 5))
