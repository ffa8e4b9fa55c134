"""Stable-Baselines3's own TD3 trains the sparse polynomial actor, penalty included (real SB3, real
CDR env, no mocks)."""

from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest
import torch

pytest.importorskip("stable_baselines3")

from stable_baselines3 import TD3
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.torch_layers import NatureCNN

import sparsepolicy  # (registers the environments)
from sparsepolicy._threads import set_threads
from sparsepolicy.envs import local_actor_layout, pde_entry
from sparsepolicy.experiments import preset
from sparsepolicy.experiments.build import build_actor
from sparsepolicy.integrations.sb3 import (
    SparsePolyActor,
    SparsePolyTD3Policy,
    equations,
    sparse_actor,
)
from sparsepolicy.policies import Equations, LocalPolynomialActor, SparsePolynomialActor

set_threads(1)  # 2-core CI machines: oversubscribed threads are ~10x slower

CDR = "sparsepolicy/ConvectionDiffusionReaction-v0"
NAMES = [f"m{i}" for i in range(1, 9)] + ["nu", "c", "r"]
#: Every actor the SB3 policy builds: the per-actuator law under each sparsity, the shared law.
ACTOR_KINDS = {
    "poly-l0": {"sparsity": "l0"},
    "poly-l1": {"sparsity": "l1"},
    "poly-none": {"sparsity": "none"},
    "local-l0": {"sparsity": "l0", "local": local_actor_layout(pde_entry("cdr").pde, 4)},
    "local-l1": {"sparsity": "l1", "local": local_actor_layout(pde_entry("cdr").pde, 4)},
    "poly-parameter-degree": {"sparsity": "l0", "n_parameters": 3, "parameter_degree": 1},
    "local-parameter-degree": {
        "sparsity": "l0",
        "local": local_actor_layout(pde_entry("cdr").pde, 4),
        "parameter_degree": 1,
    },
}


def make_model(env, **policy_kwargs):
    return TD3(
        SparsePolyTD3Policy,
        env,
        learning_rate=3e-3,
        buffer_size=5_000,
        learning_starts=200,
        batch_size=64,
        action_noise=NormalActionNoise(np.zeros(8), 0.1 * np.ones(8)),
        policy_kwargs={"net_arch": [64, 64], "input_names": NAMES, **policy_kwargs},
        seed=0,
    )


@pytest.fixture(scope="module")
def env():
    return gym.make(CDR)  # 50-step episodes


@pytest.fixture(scope="module")
def trained(env):
    """The same seed trained with a large L0 penalty and without: ``{penalty: (model, L0_0)}``."""
    out = {}
    for penalty in (1.0, 0.0):
        model = make_model(env, sparsity="l0", l0_penalty=penalty)
        before = sparse_actor(model).dictionary.gate.expected_l0().item()
        model.learn(total_timesteps=1200)
        out[penalty] = model, before
    return out


@pytest.fixture(scope="module")
def observations(env):
    """``(40, 11)`` float32 observations from a few episodes under random actions."""
    rng = np.random.default_rng(0)
    obs = []
    for seed in range(4):
        o, _ = env.reset(seed=seed)
        for _ in range(10):
            obs.append(o)
            o, *_ = env.step(rng.uniform(-1, 1, 8).astype(np.float32))
    return np.stack(obs)


def test_sb3_td3_applies_the_l0_penalty(trained):
    (penalised, l0_start), (free, free_start) = trained[1.0], trained[0.0]
    assert l0_start == free_start  # same seed, same initial gates
    l0 = sparse_actor(penalised).dictionary.gate.expected_l0().item()
    l0_free = sparse_actor(free).dictionary.gate.expected_l0().item()
    assert l0 < 0.85 * l0_free, (l0, l0_free)
    # Polyak averaging carries the pruning into the target actor, which stays in eval mode.
    target = penalised.policy.actor_target
    assert target.sparse_actor.dictionary.gate.expected_l0().item() < 0.95 * l0_free
    assert not target.training and not target.sparse_actor.dictionary.gate.training
    assert isinstance(penalised.policy.actor, SparsePolyActor)


@pytest.mark.parametrize("sparsity", ["l0", "l1", "none"])
def test_actor_step_adds_exactly_the_penalty_gradient(env, sparsity):
    policy = SparsePolyTD3Policy(
        env.observation_space, env.action_space, lambda _: 0.0, net_arch=[8], sparsity=sparsity
    )
    policy.set_training_mode(True)
    actor, params = policy.actor, list(policy.actor.parameters())
    obs = torch.randn(16, 11)
    actor.optimizer.zero_grad()
    actor(obs).square().mean().backward()  # stands in for SB3's actor_loss.backward()
    loss_grads = [p.grad.clone() for p in params]
    penalty = actor.regularization_loss()
    if penalty.requires_grad:
        penalty_grads = torch.autograd.grad(penalty, params, allow_unused=True)
    else:
        penalty_grads = [None] * len(params)
    actor.optimizer.step()  # lr 0: only the pre-step hook acts on .grad
    for p, g, pg in zip(params, loss_grads, penalty_grads, strict=True):
        torch.testing.assert_close(p.grad, g if pg is None else g + pg, rtol=0, atol=1e-7)
    assert sparsity == "none" or any(pg is not None and pg.abs().sum() > 0 for pg in penalty_grads)


def test_equations_reproduce_deterministic_predict(trained, observations):
    model = trained[1.0][0]
    laws = equations(model)
    assert isinstance(laws, Equations)
    assert [s.name for s in laws.symbols] == NAMES
    assert str(laws).startswith("a1 = tanh(")
    actions, _ = model.predict(observations, deterministic=True)
    np.testing.assert_allclose(laws.to_callable()(observations), actions, rtol=0, atol=1e-5)
    # The policy, its SB3 actor and the wrapped actor all lead to the online actor's law.
    for holder in (model.policy, model.policy.actor, sparse_actor(model)):
        assert sparse_actor(holder) is model.policy.actor.mu
    # deterministic=True means deterministic gates even if the policy is in training mode.
    model.policy.set_training_mode(True)
    with torch.no_grad():
        direct = model.policy(torch.as_tensor(observations), deterministic=True).numpy()
    np.testing.assert_allclose(direct, actions, rtol=0, atol=1e-6)
    assert model.policy.actor.training  # mode restored


def test_save_load_round_trips_the_policy(trained, observations, tmp_path):
    model = trained[1.0][0]
    model.save(tmp_path / "model.zip")
    loaded = TD3.load(tmp_path / "model.zip")
    assert isinstance(loaded.policy, SparsePolyTD3Policy)
    np.testing.assert_array_equal(
        loaded.predict(observations, deterministic=True)[0],
        model.predict(observations, deterministic=True)[0],
    )
    assert str(equations(loaded)) == str(equations(model))
    assert loaded.policy.actor.sparse_actor.config() == model.policy.actor.sparse_actor.config()
    # The policy alone (SB3's BaseModel.save/load) rebuilds from its constructor parameters.
    model.policy.save(tmp_path / "policy.pt")
    policy = SparsePolyTD3Policy.load(tmp_path / "policy.pt")
    np.testing.assert_array_equal(
        policy.predict(observations, deterministic=True)[0],
        model.predict(observations, deterministic=True)[0],
    )


@pytest.mark.parametrize("kind", ACTOR_KINDS)
def test_actor_and_model_save_load_for_every_actor_kind(env, observations, tmp_path, kind):
    model = make_model(env, **ACTOR_KINDS[kind])
    with torch.no_grad():  # away from the seeded initial law, so a load that drops it shows
        for p in model.policy.actor.parameters():
            p.add_(0.1 * torch.randn_like(p))
    expected = model.predict(observations, deterministic=True)[0]
    # the actor alone: SB3's BaseModel.save, then the class's load from its constructor arguments
    model.policy.actor.save(tmp_path / "actor.pt")
    actor = SparsePolyActor.load(tmp_path / "actor.pt")
    assert actor.sparse_actor.config() == sparse_actor(model).config()
    np.testing.assert_array_equal(actor.predict(observations, deterministic=True)[0], expected)
    assert str(equations(actor)) == str(equations(model))
    # the whole model
    model.save(tmp_path / "model.zip")
    loaded = TD3.load(tmp_path / "model.zip")
    assert type(sparse_actor(loaded)) is type(sparse_actor(model))
    np.testing.assert_array_equal(loaded.predict(observations, deterministic=True)[0], expected)
    assert str(equations(loaded)) == str(equations(model))


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"sparsity": "l2"}, "sparsity"),
        ({"degree": -1}, "degree"),
        ({"l0_penalty": -1.0}, "l0_penalty"),
        ({"l1_penalty": float("nan")}, "l1_penalty"),
        ({"input_names": ["m1", "m2"]}, "input_names"),
        ({"features_extractor_class": NatureCNN}, "features_extractor_class"),
    ],
)
def test_bad_policy_kwargs_raise_naming_the_argument(env, kwargs, name):
    with pytest.raises(ValueError, match=name):
        TD3(SparsePolyTD3Policy, env, buffer_size=100, policy_kwargs=kwargs)


@pytest.mark.parametrize("parameter_degree", [None, 1])
def test_the_sb3_law_has_the_library_training_builds(env, parameter_degree):
    """One library builder: SB3's per-actuator and shared laws are the training run's."""
    cdr = preset("smoke", "cdr", parameter_degree=parameter_degree)
    pde = cdr.pde_entry.pde
    model = make_model(env, n_parameters=3, parameter_degree=parameter_degree)
    trained = build_actor(cdr, pde)
    assert sparse_actor(model).library.config() == trained.library.config()
    local = make_model(env, local=local_actor_layout(pde, 4), parameter_degree=parameter_degree)
    shared = build_actor(replace(cdr, agent="l0-local-td3", local_window=4), pde)
    assert sparse_actor(local).library.config() == shared.library.config()


def test_sparse_actor_refuses_other_policies(env):
    with pytest.raises(TypeError, match="SparsePolyTD3Policy"):
        equations(TD3("MlpPolicy", env, buffer_size=100))
    actor = SparsePolynomialActor(11, 8)
    assert sparse_actor(actor) is actor


def test_the_shared_local_law_trains_under_sb3_and_exports_as_the_policy(
    env, observations, tmp_path
):
    model = make_model(env, **ACTOR_KINDS["local-l0"])
    actor = sparse_actor(model)
    assert isinstance(actor, LocalPolynomialActor) and actor.library.n_features == 120
    before = actor.dictionary.xi.detach().clone()
    model.learn(total_timesteps=400)
    assert not torch.equal(actor.dictionary.xi.detach(), before)  # SB3's updates reach it
    law = equations(model)
    np.testing.assert_allclose(
        law.to_callable()(observations),
        model.predict(observations, deterministic=True)[0],
        atol=1e-5,
    )
    assert str(law).startswith("a_i = tanh(")
    model.save(tmp_path / "model.zip")
    loaded = TD3.load(tmp_path / "model.zip")
    assert str(equations(loaded)) == str(law)


def test_sb3_trains_the_sparse_law_on_an_external_task_in_its_own_signal_names():
    from task_envs import drift_task

    task = drift_task(observation_names=("x1", "x2"), action_names=("u",))
    entry = sparsepolicy.register_pde("drift-sb3", task, replace=True)
    env = gym.make(entry.env_id)  # a TaskEnv: the product's [-1, 1] actions, mu appended
    model = TD3(
        SparsePolyTD3Policy,
        env,
        learning_starts=100,
        batch_size=32,
        policy_kwargs={"net_arch": [32, 32], "input_names": list(task.signal_names)},
        seed=0,
    )
    before = sparse_actor(model).dictionary.xi.detach().clone()
    model.learn(total_timesteps=300)
    assert not torch.equal(sparse_actor(model).dictionary.xi.detach(), before)
    law = equations(model, action_names=list(task.law_action_names))
    obs = np.stack([env.reset(seed=s)[0] for s in range(8)])
    np.testing.assert_allclose(
        law.to_callable()(obs), model.predict(obs, deterministic=True)[0], atol=1e-5
    )
    assert str(law).startswith("u = tanh(") and "x1" in str(law) and " k" in str(law)
