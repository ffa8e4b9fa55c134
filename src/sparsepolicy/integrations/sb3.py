"""Stable-Baselines3 integration: train the L0-sparse polynomial actor with SB3's own ``TD3``.

``stable_baselines3.TD3(SparsePolyTD3Policy, env, policy_kwargs=dict(...))`` trains
``a = tanh(Theta(s) (Xi . Z))`` (``SparsePolynomialActor``) against SB3's twin critics, with the
actor's penalty ``regularization_loss()`` in every actor update, and ``equations(model)``
exports the learned law as our ``Equations``. SB3's algorithm is used as it is (not subclassed).

How the penalty enters. SB3's ``TD3.train`` does ``actor.optimizer.zero_grad();
actor_loss.backward(); actor.optimizer.step()`` with ``actor_loss = -Q1(s, pi(s)).mean()``. The
actor's optimizer (SB3's ``optimizer_class``, Adam by default) carries one step pre-hook,
``SparsePolyActor.add_regularization_gradient``, which backpropagates
``regularization_loss()`` just before the step. Gradients add, so the step uses the gradient of
``-Q1(s, pi(s)).mean() + regularization_loss()``, the actor loss of ``sparsepolicy.agents.TD3``.
The critic's optimizer has no hook.

Gates. The hard-concrete gates are sampled in ``train()`` mode and deterministic in ``eval()``
mode. SB3 switches the actor to training mode for its gradient steps (sampled gates in the actor
loss) and to eval mode in ``predict`` (data collection and evaluation: deterministic gates; TD3
explores only through ``action_noise``). The target actor is always in eval mode
(deterministic gates in the TD targets), as in ``sparsepolicy.agents.TD3``.

Actions. SB3's actor outputs normalised actions in ``[-1, 1]``; ``predict`` maps them to the
env's ``Box`` by ``low + (a + 1) (high - low) / 2``. Our environments' action space is
``[-1, 1]``, so there the normalised action is the action the env receives.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import torch
from gymnasium import spaces
from torch import nn

try:
    from stable_baselines3.common.base_class import BaseAlgorithm
    from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, FlattenExtractor
    from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
    from stable_baselines3.td3.policies import Actor, TD3Policy
except ImportError as err:  # pragma: no cover - exercised only without the extra
    raise ImportError(
        "sparsepolicy.integrations.sb3 needs Stable-Baselines3; install it with "
        "`pip install sparsepolicy[sb3]`"
    ) from err

from sparsepolicy.policies._validation import check_int, check_number
from sparsepolicy.policies.actors import LocalPolynomialActor, SparsePolynomialActor
from sparsepolicy.policies.dictionary import SPARSITIES, ActiveTerms
from sparsepolicy.policies.equations import Equations
from sparsepolicy.policies.libraries import observation_library

__all__ = ["SparsePolyActor", "SparsePolyTD3Policy", "equations", "sparse_actor"]


class SparsePolyActor(Actor):
    """SB3's TD3 ``Actor`` whose network ``mu`` is a ``SparsePolynomialActor`` (or, with
    ``local``, a ``LocalPolynomialActor``: one law shared by every actuator).

    ``forward`` is SB3's: flatten the observation ``(batch, obs_dim)`` (float32), then
    ``mu``: ``(batch, obs_dim) -> (batch, act_dim)`` normalised actions in ``[-1, 1]``.

    Args:
        observation_space: A flat ``Box`` of shape ``(obs_dim,)``.
        action_space: A ``Box`` of shape ``(act_dim,)``.
        net_arch: Ignored (SB3's actor MLP widths; the law replaces the MLP).
        features_extractor: SB3's ``FlattenExtractor`` of ``observation_space``.
        features_dim: ``obs_dim``.
        activation_fn: Ignored (kept for SB3's constructor contract).
        normalize_images: Passed to SB3 (irrelevant for flat observations).
        library: ``PolynomialLibrary.config()`` on ``features_dim`` inputs (the per-actuator
            law), or ``None`` with ``local``.
        local: The ``LocalPolynomialActor`` layout arguments and its ``degree``
            (``envs.local_actor_layout``), or ``None``.
        sparsity: ``"l0"``, ``"l1"`` or ``"none"``.
        l0_penalty: Weight of the expected L0 norm.
        l1_penalty: Weight of ``||Xi||_1``.
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        net_arch: list[int],
        features_extractor: nn.Module,
        features_dim: int,
        activation_fn: type[nn.Module] = nn.ReLU,
        normalize_images: bool = True,
        *,
        library: Mapping[str, Any] | None = None,
        local: Mapping[str, Any] | None = None,
        sparsity: str = "l0",
        l0_penalty: float = 5e-4,
        l1_penalty: float = 5e-3,
    ) -> None:
        # SB3 builds its MLP as ``mu``; it is replaced by the sparse law (same call, same shapes).
        super().__init__(
            observation_space,
            action_space,
            [],
            features_extractor,
            features_dim,
            activation_fn,
            normalize_images,
        )
        sparse = {"sparsity": sparsity, "l0_penalty": l0_penalty, "l1_penalty": l1_penalty}
        act_dim = int(action_space.shape[0])
        if local is not None:
            self.mu = LocalPolynomialActor(features_dim, act_dim, **local, **sparse)
        else:
            self.mu = SparsePolynomialActor(features_dim, act_dim, dict(library), **sparse)

    @property
    def sparse_actor(self) -> SparsePolynomialActor | LocalPolynomialActor:
        """The wrapped sparse actor (``mu``)."""
        return self.mu

    def regularization_loss(self) -> torch.Tensor:
        """The actor's penalty (``l0_penalty * E[L0]``, ``l1_penalty * ||Xi||_1`` or 0), scalar."""
        return self.mu.regularization_loss()

    def add_regularization_gradient(self, *_hook_args: Any) -> None:
        """Backpropagate ``regularization_loss()`` into the parameters' ``.grad`` (accumulating).

        The single place the penalty enters SB3's actor update: registered as the actor
        optimizer's step pre-hook, so it runs after SB3's ``actor_loss.backward()`` and before
        the step. The hook's arguments ``(optimizer, args, kwargs)`` are ignored. A penalty
        without gradient (``"none"``) is skipped.
        """
        penalty = self.regularization_loss()
        if penalty.requires_grad:
            penalty.backward()

    def active_terms(self) -> ActiveTerms:
        """Active coefficients at test time (see ``SparsePolynomialActor.active_terms``)."""
        return self.mu.active_terms()

    def equations(self, **kwargs: Any) -> Equations:
        """The test-time law (see ``SparsePolynomialActor.equations`` and :func:`equations`)."""
        return self.mu.equations(**kwargs)

    def _predict(self, observation: PyTorchObs, deterministic: bool = False) -> torch.Tensor:
        """``(batch, obs_dim) -> (batch, act_dim)``; ``deterministic=True`` always uses the
        deterministic gates, even in training mode."""
        if deterministic and self.training:
            self.mu.eval()
            try:
                return self(observation)
            finally:
                self.mu.train()
        return self(observation)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        """SB3's arguments and the law's: ``library`` for the per-actuator law, ``local`` (its
        whole config but the sizes and the penalty) for the shared one."""
        data = super()._get_constructor_parameters()
        config = self.mu.config()
        sparse = ("sparsity", "l0_penalty", "l1_penalty")
        data.update({k: config[k] for k in sparse})
        if isinstance(self.mu, LocalPolynomialActor):
            skip = {"obs_dim", "act_dim", *sparse}
            data["local"] = {k: v for k, v in config.items() if k not in skip}
        else:
            data["library"] = config["library"]
        return data


class SparsePolyTD3Policy(TD3Policy):
    """SB3 ``TD3Policy`` with the sparse polynomial actor and SB3's MLP twin critics.

    Pass the class to ``stable_baselines3.TD3`` and the arguments after ``*`` (and any of SB3's)
    in ``policy_kwargs``. Observations must be a flat ``Box`` ``(obs_dim,)``, read by the law as
    they are (``FlattenExtractor``); actions ``(act_dim,)`` normalised to ``[-1, 1]``.

    Args:
        observation_space: Flat ``Box`` of shape ``(obs_dim,)``.
        action_space: ``Box`` of shape ``(act_dim,)``.
        lr_schedule: SB3's learning-rate schedule.
        net_arch: SB3's ``net_arch``: the critic's hidden widths (a list, or a dict whose ``"qf"``
            entry is used; ``"pi"`` is ignored). Default: SB3's ``[400, 300]``.
        activation_fn: The critic's activation.
        features_extractor_class: Must be ``FlattenExtractor`` (the law reads raw observations).
        features_extractor_kwargs: Its keyword arguments.
        normalize_images: SB3's flag (irrelevant for flat observations).
        optimizer_class: Optimiser of actor and critic (Adam); the actor's gets the penalty hook.
        optimizer_kwargs: Its keyword arguments, besides the learning rate.
        n_critics: Number of critics.
        share_features_extractor: SB3's flag (the flatten extractor has no weights).
        degree: Maximum total degree of the polynomial library, >= 0.
        sparsity: ``"l0"`` (hard-concrete gates), ``"l1"`` or ``"none"``.
        l0_penalty: Weight of the expected L0 norm (paper: 5e-4).
        l1_penalty: Weight of ``||Xi||_1`` (paper: 5e-3).
        input_names: ``obs_dim`` identifiers for the library's variables (e.g. ``m1..m8, mu``),
            default ``x1..``.
        n_parameters: How many of the observation's last entries are the PDE's parameters
            (KS: 1, ``mu``), whose joint degree ``parameter_degree`` caps.
        parameter_degree: Highest total degree of the parameters in a term (``None``: only
            ``degree``), as ``TrainConfig.parameter_degree``; also for the shared law.
        local: One law shared by every actuator instead of one per actuator: the layout
            arguments of ``LocalPolynomialActor``, for a registered PDE
            ``envs.local_actor_layout(pde, window)``; then ``input_names`` is
            not used (the layout names the observation).

    Raises:
        ValueError: Naming the argument, for an invalid ``degree``, ``sparsity``,
            ``l0_penalty``, ``l1_penalty``, ``input_names``, ``features_extractor_class``, or a
            non-flat ``observation_space``.
    """

    actor: SparsePolyActor
    actor_target: SparsePolyActor

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        net_arch: list[int] | dict[str, list[int]] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        features_extractor_class: type[BaseFeaturesExtractor] = FlattenExtractor,
        features_extractor_kwargs: dict[str, Any] | None = None,
        normalize_images: bool = True,
        optimizer_class: type[torch.optim.Optimizer] = torch.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        n_critics: int = 2,
        share_features_extractor: bool = False,
        *,
        degree: int = 3,
        sparsity: str = "l0",
        l0_penalty: float = 5e-4,
        l1_penalty: float = 5e-3,
        input_names: Sequence[str] | None = None,
        n_parameters: int = 0,
        parameter_degree: int | None = None,
        local: Mapping[str, Any] | None = None,
    ) -> None:
        if not isinstance(observation_space, spaces.Box) or len(observation_space.shape) != 1:
            raise ValueError(
                f"observation_space must be a flat Box (obs_dim,), got {observation_space}"
            )
        if features_extractor_class is not FlattenExtractor:
            raise ValueError(
                "features_extractor_class must be FlattenExtractor (the sparse law reads the "
                f"observation itself), got {features_extractor_class!r}"
            )
        if sparsity not in SPARSITIES:
            raise ValueError(f"sparsity must be one of {SPARSITIES}, got {sparsity!r}")
        check_int("degree", degree, 0)
        check_number("l0_penalty", l0_penalty)
        check_number("l1_penalty", l1_penalty)
        # Set before TD3Policy.__init__, which builds the actors through make_actor.
        self.sparse_kwargs = {
            "sparsity": sparsity,
            "l0_penalty": float(l0_penalty),
            "l1_penalty": float(l1_penalty),
        }
        self.degree, self.input_names = int(degree), input_names
        self.n_parameters, self.parameter_degree = n_parameters, parameter_degree
        degrees = {"degree": int(degree), "parameter_degree": parameter_degree}
        if local is not None:
            self.sparse_kwargs["local"] = {**dict(local), **degrees}
        else:
            obs_dim = int(observation_space.shape[0])
            names = [f"x{i + 1}" for i in range(obs_dim)] if input_names is None else input_names
            if isinstance(names, str) or len(names) != obs_dim:
                raise ValueError(f"input_names must be {obs_dim} names (obs_dim); got {names!r}")
            self.sparse_kwargs["library"] = observation_library(
                names, n_parameters=n_parameters, **degrees
            ).config()
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            net_arch,
            activation_fn,
            features_extractor_class,
            features_extractor_kwargs,
            normalize_images,
            optimizer_class,
            optimizer_kwargs,
            n_critics,
            share_features_extractor,
        )

    def _build(self, lr_schedule: Schedule) -> None:
        super()._build(lr_schedule)
        self.actor.optimizer.register_step_pre_hook(self.actor.add_regularization_gradient)

    def make_actor(
        self, features_extractor: BaseFeaturesExtractor | None = None
    ) -> SparsePolyActor:
        actor_kwargs = self._update_features_extractor(self.actor_kwargs, features_extractor)
        return SparsePolyActor(**actor_kwargs, **self.sparse_kwargs).to(self.device)

    def _predict(self, observation: PyTorchObs, deterministic: bool = False) -> torch.Tensor:
        return self.actor._predict(observation, deterministic=deterministic)

    def train(self, mode: bool = True) -> SparsePolyTD3Policy:
        """``nn.Module.train``, except that the target networks always stay in eval mode."""
        super().train(mode)
        self.actor_target.train(False)
        self.critic_target.train(False)
        return self

    def set_training_mode(self, mode: bool) -> None:
        """Actor and critic to training (``True``) or eval mode; the targets stay in eval mode."""
        super().set_training_mode(mode)
        self.actor_target.set_training_mode(False)
        self.critic_target.set_training_mode(False)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        local = self.sparse_kwargs.get("local")
        data.update(
            degree=self.degree,
            sparsity=self.sparse_kwargs["sparsity"],
            l0_penalty=self.sparse_kwargs["l0_penalty"],
            l1_penalty=self.sparse_kwargs["l1_penalty"],
            input_names=None if self.input_names is None else list(self.input_names),
            n_parameters=self.n_parameters,
            parameter_degree=self.parameter_degree,
            local=None
            if local is None
            else {k: v for k, v in local.items() if k not in ("degree", "parameter_degree")},
        )
        return data


def sparse_actor(
    model_or_policy: BaseAlgorithm | SparsePolyTD3Policy | SparsePolyActor | SparsePolynomialActor,
) -> SparsePolynomialActor | LocalPolynomialActor:
    """The sparse actor that a model's ``predict`` uses (the online actor).

    Raises:
        TypeError: If the argument holds no ``SparsePolyTD3Policy``.
    """
    obj = model_or_policy.policy if isinstance(model_or_policy, BaseAlgorithm) else model_or_policy
    if isinstance(obj, SparsePolyTD3Policy):
        obj = obj.actor
    if isinstance(obj, SparsePolyActor):
        obj = obj.sparse_actor
    if not isinstance(obj, (SparsePolynomialActor, LocalPolynomialActor)):
        raise TypeError(
            "model_or_policy must be an SB3 model with a SparsePolyTD3Policy, the policy or its "
            f"actor, got {type(model_or_policy).__name__}"
        )
    return obj


def equations(
    model_or_policy: BaseAlgorithm | SparsePolyTD3Policy | SparsePolyActor | SparsePolynomialActor,
    **kwargs: Any,
) -> Equations:
    """The learned test-time control law of an SB3 model as our ``Equations``.

    The law is the online actor with deterministic gates, i.e. what
    ``model.predict(obs, deterministic=True)`` computes. Its inputs are the observation's columns
    ``(..., obs_dim)`` as the policy sees them (after any ``VecNormalize``, which SB3 applies
    outside the policy). Its outputs ``(..., act_dim)`` are SB3's NORMALISED actions in
    ``[-1, 1]``; ``predict`` hands the env ``low + (a + 1) (high - low) / 2``, which is ``a``
    itself for a ``[-1, 1]`` action space such as our environments'. The law is the policy for
    every sparsity: an L1 law keeps every nonzero coefficient (fix a mask with
    ``policies.prune_actor`` for a short one).

    Args:
        model_or_policy: An SB3 model (``TD3``) built with ``SparsePolyTD3Policy``, the policy,
            or its actor.
        **kwargs: ``precision``, ``physical`` and ``action_names`` of
            ``SparsePolynomialActor.equations``.

    Raises:
        TypeError: If the argument holds no ``SparsePolyTD3Policy``.
    """
    return sparse_actor(model_or_policy).equations(**kwargs)
