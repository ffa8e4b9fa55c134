"""The tiny actor and batches the agents' hand-computation tests share."""

import torch
from torch import nn

from sparsepolicy.agents import Transitions


class LinearActor(nn.Module):
    """The smallest actor honouring the contract: ``tanh(W s)`` with an L2 'regulariser', and the
    stochastic policies' ``preactivation`` ``W s``."""

    def __init__(self, obs_dim, act_dim, penalty=0.0):
        super().__init__()
        self.linear = nn.Linear(obs_dim, act_dim, bias=False)
        self.act_dim, self.penalty = act_dim, penalty

    def preactivation(self, obs):
        return self.linear(obs)

    def forward(self, obs):
        return torch.tanh(self.preactivation(obs))

    def regularization_loss(self):
        return self.penalty * self.linear.weight.square().sum()


def batch(n=5, terminated=None, seed=0):
    """``n`` random transitions of 3-d observations and 2-d actions in [-1, 1]."""
    g = torch.Generator().manual_seed(seed)
    term = torch.zeros(n) if terminated is None else torch.tensor(terminated, dtype=torch.float32)
    return Transitions(
        obs=torch.randn(n, 3, generator=g),
        action=torch.rand(n, 2, generator=g) * 2 - 1,
        reward=torch.randn(n, generator=g),
        next_obs=torch.randn(n, 3, generator=g),
        terminated=term,
    )
