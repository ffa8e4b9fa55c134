"""Augmented random search over a sparse law's coefficients: no critic, no gradient.

Mania, Guy and Recht (NeurIPS 2018) showed that random search over the weights of a linear
policy matches deep RL on the MuJoCo benchmarks. Here the policy is a dictionary law
``a = tanh(Theta(s) Xi)``, linear in its coefficients, so the same search applies to it. Each
round draws ``directions`` Gaussian directions ``delta_k`` of ``Xi``, runs the laws
``Xi + nu delta_k`` and ``Xi - nu delta_k`` for one episode on each of the same parameters
(antithetic pairs on common parameters: the difference of a pair's returns is the direction's
effect, not the parameter's), and steps along the ``top_directions`` best of them (ARS V1-t):

    Xi <- Xi + alpha / (b sigma_R) sum_k (R_k+ - R_k-) delta_k,

``R_k+-`` the mean return of a law over its episodes, ``sigma_R`` the std of the ``2 b`` returns
used. Sparsity comes from the proximal step of an L1 penalty after each step, which sets every
coefficient within ``shrinkage`` of zero to exactly zero and moves the others towards it by
``shrinkage``: the law's zeros are exact, as the law card and the pruning expect. The whole
round runs as one batched env of ``2 x directions x parameters`` episodes
(:class:`~sparsepolicy.experiments.collect.SearchCollection`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import torch
from torch import nn

from sparsepolicy._fields import check_fields, option
from sparsepolicy.agents.base import Agent

__all__ = ["ARS", "ARSConfig"]


@dataclass(frozen=True)
class ARSConfig:
    """Random-search hyperparameters (Mania et al. 2018's V1-t; the defaults measured on KS,
    docs/algorithms.md)."""

    section: ClassVar[str] = "ars"

    directions: int = option(
        8, "Random directions of the coefficients per round (N; num_envs: a multiple of 2 N)."
    )
    """The round's episodes are ``num_envs = 2 N x`` parameters: each direction's two laws run
    on the same parameters."""
    top_directions: int = option(
        4, "Best directions, by their better return, that each step follows (b <= N)."
    )
    step_size: float = option(
        0.02, "Step size alpha, in coefficient units per unit of normalised return difference."
    )
    noise_std: float = option(0.03, "Perturbation size nu of each direction, in coefficient units.")
    shrinkage: float = option(
        0.0, "L1 proximal step per round in coefficient units, the law's sparsity (0: none)."
    )
    horizon: int | None = option(
        None, "Control steps of each search episode, at most max_episode_steps (None: those)."
    )
    """The evaluation always runs the protocol's episodes."""

    def __post_init__(self) -> None:
        check_fields(
            self,
            "ars.",
            {
                "directions": (lambda v: 1 <= v <= 10_000, "in [1, 10000]"),
                "top_directions": (
                    lambda v: 1 <= v <= self.directions,
                    f"in [1, directions={self.directions}]",
                ),
                "step_size": (lambda v: v > 0, "> 0"),
                "noise_std": (lambda v: v > 0, "> 0"),
                "shrinkage": (lambda v: v >= 0, ">= 0"),
                "horizon": (lambda v: v is None or 1 <= v <= 10**6, "None or >= 1"),
            },
        )


class ARS(Agent):
    """Random search over the coefficients ``Xi`` of a dictionary actor.

    Args:
        actor: A dictionary actor (``forward_with``, ``dictionary.xi``): ``SparsePolynomialActor``
            or ``LocalPolynomialActor`` with ``sparsity="l1"`` (no gates: the search's
            sparsity is its proximal step).
        obs_dim: Observation size the agent sees.
        act_dim: Action size.
        config: Hyperparameters.
        seed: Unused by the search itself (its directions come from the run's generator).
        observation_indices: If given, the law sees only these observation entries.
        time_feature: Accepted for the agent contract; the law never sees the time column.
    """

    collection = "search"
    trains_mlp = False
    sparsities = ("l1",)

    def __init__(
        self,
        actor: nn.Module,
        obs_dim: int,
        act_dim: int,
        config: ARSConfig,
        seed: int = 0,
        observation_indices: Sequence[int] | None = None,
        time_feature: bool = False,
    ):
        if not hasattr(actor, "forward_with") or getattr(actor.dictionary, "gate", None):
            raise ValueError(
                "ARS searches the coefficients of a dictionary law without gates (an l1-poly or "
                f"l1-local actor); got {type(actor).__name__}"
            )
        super().__init__(actor, obs_dim, act_dim, config, seed, observation_indices, time_feature)

    @property
    def coefficients(self) -> torch.Tensor:
        """``Xi``, ``(n_features, n_laws)``: the parameter the search moves."""
        return self.actor.dictionary.xi

    def directions(self, rng: np.random.Generator) -> np.ndarray:
        """A round's directions ``(N, n_features, n_laws)``, standard normal; on a pruned law
        only along its kept terms."""
        deltas = rng.standard_normal((self.config.directions, *self.coefficients.shape))
        if self.actor.is_pruned:
            deltas = deltas * self.actor.dictionary.mask.cpu().numpy()
        return deltas

    def round_weights(self, deltas: np.ndarray, per_direction: int) -> torch.Tensor:
        """The round's laws ``(2 N per_direction, n_features, n_laws)``: for direction ``k``,
        ``per_direction`` rows of ``Xi + nu delta_k``, then as many of ``Xi - nu delta_k``."""
        xi = self.coefficients.detach()
        step = self.config.noise_std * torch.as_tensor(deltas, dtype=xi.dtype, device=xi.device)
        laws = torch.stack([xi + step, xi - step], dim=1)  # (N, 2, F, L)
        return laws.repeat_interleave(per_direction, dim=1).reshape(-1, *xi.shape)

    @torch.no_grad()
    def act_with(self, obs: np.ndarray, weights: torch.Tensor) -> np.ndarray:
        """The actions of the round's laws, row ``b`` of ``obs`` under ``weights[b]``."""
        action = self.actor.forward_with(self.view(self.tensor(obs)), weights)
        return np.clip(action.cpu().numpy(), -1.0, 1.0).astype(np.float32)

    def update(self, returns: np.ndarray, deltas: np.ndarray) -> dict[str, float]:
        """One search step from the round's episode returns ``(2 N per_direction,)`` (in
        :meth:`round_weights`' order) and its directions; then the proximal L1 step."""
        cfg = self.config
        pairs = returns.reshape(cfg.directions, 2, -1).mean(axis=2)  # (N, 2): R+, R-
        best = np.argsort(-pairs.max(axis=1), kind="stable")[: cfg.top_directions]
        used = pairs[best]
        spread = float(used.std())
        if spread > 0:
            weights = (used[:, 0] - used[:, 1]) / (cfg.top_directions * spread)
            step = cfg.step_size * np.tensordot(weights, deltas[best], axes=1)
            with torch.no_grad():
                xi = self.coefficients
                xi += torch.as_tensor(step, dtype=xi.dtype, device=xi.device)
                if cfg.shrinkage > 0:
                    xi.copy_(torch.sign(xi) * (xi.abs() - cfg.shrinkage).clamp(min=0.0))
                if self.actor.is_pruned:
                    xi.mul_(self.actor.dictionary.mask)
        self.updates += 1
        return {
            "return_spread": spread,
            "best_return": float(used.max()),
            "active_terms": float(self.actor.active_terms().count),
        }
