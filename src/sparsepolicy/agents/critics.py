"""Critics and the update steps that TD3, DDPG and SAC share."""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

import numpy as np
import torch
from torch import nn

from sparsepolicy.policies import InputNormalizer

__all__ = ["CRITICS", "LocalQ", "StackedQ", "critic_step", "fit_normalizers", "polyak"]

#: What a TD3 / DDPG critic reads (``TD3Config.critic``).
CRITICS = ("global", "local")


class StackedQ(nn.Module):
    """``n_critics`` Q networks ``Q_i(s, a)`` evaluated as one batched computation.

    The weights of the networks are stacked (``(n_critics, in, out)``) so a forward pass is one
    ``baddbmm`` per layer instead of separate MLPs. Initialised like ``nn.Linear``.

    Args:
        obs_dim: Observation size.
        act_dim: Action size.
        hidden: Hidden layer sizes.
        precision: ``"float32"`` or ``"bfloat16"``: the products of the layer matmuls are
            taken in bf16 (weights stay fp32 and receive fp32 gradients).
        normalize_inputs: Standardise the observation part of the input with a frozen
            ``InputNormalizer`` (identity until fitted).
        n_critics: Number of Q networks (TD3 and SAC: 2, DDPG: 1).
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        hidden: Sequence[int] = (256, 256),
        precision: str = "float32",
        normalize_inputs: bool = False,
        n_critics: int = 2,
    ):
        super().__init__()
        if n_critics < 1:
            raise ValueError(f"n_critics must be >= 1; got {n_critics}")
        self.n_critics = n_critics
        self.obs_normalizer = InputNormalizer(obs_dim) if normalize_inputs else nn.Identity()
        self.compute_dtype = {"float32": torch.float32, "bfloat16": torch.bfloat16}[precision]
        dims = [obs_dim + act_dim, *hidden, 1]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for fan_in, fan_out in itertools.pairwise(dims):
            bound = 1.0 / math.sqrt(fan_in)
            self.weights.append(
                nn.Parameter(torch.empty(n_critics, fan_in, fan_out).uniform_(-bound, bound))
            )
            self.biases.append(
                nn.Parameter(torch.empty(n_critics, 1, fan_out).uniform_(-bound, bound))
            )

    def _mlp(self, x: torch.Tensor, n: int) -> torch.Tensor:
        weights, biases = list(self.weights), list(self.biases)
        if n != self.n_critics:
            # Only a part of the stack (``q1``). The whole stack is never sliced: the backward
            # of a slice writes a zero-filled copy of every weight.
            weights, biases = [w[:n] for w in weights], [b[:n] for b in biases]
        dtype = self.compute_dtype  # bf16: products and hidden activations (``to`` is free in fp32)
        x = x.to(dtype)
        for w, b in zip(weights[:-1], biases[:-1], strict=True):
            x = torch.relu(torch.baddbmm(b.to(dtype), x, w.to(dtype)))
        # The output layer has one unit: a product and an fp32 sum over the hidden units. A
        # bmm with a single output column runs at 2% of the matmul rate on the CPU and took a
        # fifth of the critic step (docs/speed.md, "TD3 updates"). Q is returned in fp32, since
        # Q values of a few hundred would lose their units digit in bf16.
        w, b = weights[-1], biases[-1]
        return (x * w.to(dtype).transpose(1, 2)).sum(-1, dtype=torch.float32) + b[..., 0]

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Every Q value, ``(n_critics, B)``."""
        x = torch.cat([self.obs_normalizer(obs), action], dim=-1)
        return self._mlp(x.unsqueeze(0).expand(self.n_critics, -1, -1), self.n_critics)

    def q1(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """The first Q network only (the actor's objective), ``(B,)``."""
        x = torch.cat([self.obs_normalizer(obs), action], dim=-1)
        return self._mlp(x.unsqueeze(0), 1)[0]


class LocalQ(nn.Module):
    """``Q_j(s, a) = mean_i q_j(z_i, mean_k z_k, a_i, mean_k a_k)``: one stack of Q networks
    shared by every actuator.

    ``z_i`` is actuator ``i``'s window of sensors and its local parameters (the map of
    :func:`~sparsepolicy.policies.local_inputs_matrix`); the observation's trailing global
    columns (the time to go) follow. This is a value decomposition (Sunehag et al. 2018) with
    the mean rather than the sum, since the PDEs' rewards are means over the domain, so ``Q``
    keeps its scale whatever the number of actuators; and each ``q`` also reads the means
    over the actuators of their inputs and actions (mean-field Q, Yang et al. 2018). Without
    those a shared ``q`` cannot see the cost of every actuator pushing the same way: KS
    integrates the mean actuation undamped, and on KS the critic without them taught the
    shared law to saturate on 3 of 5 runs (c1 ~ 800), with them on none of 4
    (docs/shared-laws.md, "A critic that transfers"). The weights do not depend
    on the number of actuators, so a critic learned on KS at L = 22 (8 actuators) reads
    L = 176 (64), and each transition trains ``q`` on every actuator's view of it.

    Args:
        inputs: ``(obs_dim, Na * n_local)``: ``obs[..., :obs_dim] @ inputs`` is each
            actuator's local inputs in a row.
        n_actuators: ``Na``.
        n_global: Trailing observation columns every actuator's ``q`` also reads.
        hidden, precision, normalize_inputs, n_critics: Of the shared :class:`StackedQ`
            (``normalize_inputs`` standardises the local inputs).
    """

    def __init__(
        self,
        inputs: np.ndarray,
        n_actuators: int,
        n_global: int = 0,
        hidden: Sequence[int] = (256, 256),
        precision: str = "float32",
        normalize_inputs: bool = False,
        n_critics: int = 2,
    ):
        super().__init__()
        inputs = np.asarray(inputs, dtype=np.float32)
        if inputs.ndim != 2 or n_actuators < 1 or inputs.shape[1] % n_actuators:
            raise ValueError(
                f"inputs must have shape (obs_dim, n_actuators={n_actuators} * n_local); "
                f"got {inputs.shape}"
            )
        self.obs_dim, self.n_actuators = inputs.shape[0], n_actuators
        self.n_local = inputs.shape[1] // n_actuators
        self.register_buffer("_inputs", torch.from_numpy(inputs), persistent=False)
        self.q = StackedQ(
            2 * self.n_local + n_global, 2, hidden, precision, normalize_inputs, n_critics
        )

    @property
    def n_critics(self) -> int:
        """Number of Q networks (those of the shared stack)."""
        return self.q.n_critics

    def local_observations(self, obs: torch.Tensor) -> torch.Tensor:
        """``(B, obs_dim + n_global) -> (B Na, 2 n_local + n_global)``: the observation part
        of what each ``q`` reads (``z_i``, ``mean_k z_k``, the global columns)."""
        batch = obs.shape[0]
        local = (obs[:, : self.obs_dim] @ self._inputs).reshape(batch, self.n_actuators, -1)
        shared = torch.cat([local.mean(1), obs[:, self.obs_dim :]], dim=-1)
        shared = shared[:, None].expand(-1, self.n_actuators, -1)
        return torch.cat([local, shared], dim=-1).reshape(batch * self.n_actuators, -1)

    #: What the shared networks' ``InputNormalizer`` is fitted to (``fit_normalizers``).
    normalizer_inputs = local_observations

    @staticmethod
    def local_actions(action: torch.Tensor) -> torch.Tensor:
        """``(B, Na) -> (B Na, 2)``: each actuator's action and the mean action."""
        mean = action.mean(1, keepdim=True).expand_as(action)
        return torch.stack([action, mean], dim=-1).reshape(-1, 2)

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Every Q value, ``(n_critics, B)``."""
        q = self.q(self.local_observations(obs), self.local_actions(action))
        return q.reshape(self.n_critics, obs.shape[0], self.n_actuators).mean(-1)

    def q1(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """The first Q value only (the actor's objective), ``(B,)``."""
        q = self.q.q1(self.local_observations(obs), self.local_actions(action))
        return q.reshape(obs.shape[0], self.n_actuators).mean(-1)


def critic_step(
    critic: StackedQ,
    optimizer: torch.optim.Optimizer,
    obs: torch.Tensor,
    action: torch.Tensor,
    target: torch.Tensor,
    max_grad_norm: float = 0.0,
) -> tuple[float, float]:
    """One optimiser step on the sum over critics of ``mean (Q_i(s, a) - target)^2``.

    Returns:
        The loss before the step, and the mean Q over critics and batch (a diagnostic: it
        tracks the value scale, which grows without bound when the targets have no fixed point).
    """
    q = critic(obs, action)
    loss = ((q - target) ** 2).mean(dim=1).sum()
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    if max_grad_norm:
        nn.utils.clip_grad_norm_(critic.parameters(), max_grad_norm)
    optimizer.step()
    return loss.item(), q.detach().mean().item()


@torch.no_grad()
def polyak(online: nn.Module, target: nn.Module, tau: float) -> None:
    """``target <- (1 - tau) target + tau online`` for every parameter (buffers untouched)."""
    torch._foreach_lerp_(list(target.parameters()), list(online.parameters()), tau)


def fit_normalizers(networks: Sequence[nn.Module], observations: torch.Tensor) -> None:
    """Fit every ``InputNormalizer`` inside ``networks`` to ``observations (N, obs_dim)``, or
    to what a network makes of them first (its ``normalizer_inputs``: a ``LocalQ``'s local
    rows)."""
    for net in networks:
        inputs = getattr(net, "normalizer_inputs", lambda x: x)(observations)
        for module in net.modules():
            if isinstance(module, InputNormalizer):
                module.fit(inputs)
