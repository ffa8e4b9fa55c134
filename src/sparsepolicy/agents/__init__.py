"""Reinforcement-learning agents: replay buffer, critics, and TD3, DDPG, SAC and PPO with a
pluggable actor; without a critic, random search (ARS) over a sparse law's coefficients and
analytic policy gradients (APG) through the solver."""

from sparsepolicy.agents.apg import APG, APGConfig
from sparsepolicy.agents.ars import ARS, ARSConfig
from sparsepolicy.agents.base import Agent
from sparsepolicy.agents.buffer import ReplayBuffer, Transitions
from sparsepolicy.agents.critics import LocalQ, StackedQ
from sparsepolicy.agents.ppo import PPO, PPOConfig, Rollout, generalized_advantages
from sparsepolicy.agents.sac import SAC, SACConfig
from sparsepolicy.agents.td3 import DDPG, TD3, DDPGConfig, TD3Config

#: Algorithm name -> (agent class, config class): the one registry of algorithms.
ALGORITHMS = {
    "td3": (TD3, TD3Config),
    "ddpg": (DDPG, DDPGConfig),
    "sac": (SAC, SACConfig),
    "ppo": (PPO, PPOConfig),
    "ars": (ARS, ARSConfig),
    "apg": (APG, APGConfig),
}

__all__ = [
    "ALGORITHMS",
    "APG",
    "ARS",
    "DDPG",
    "PPO",
    "SAC",
    "TD3",
    "APGConfig",
    "ARSConfig",
    "Agent",
    "DDPGConfig",
    "LocalQ",
    "PPOConfig",
    "ReplayBuffer",
    "Rollout",
    "SACConfig",
    "StackedQ",
    "TD3Config",
    "Transitions",
    "generalized_advantages",
]
