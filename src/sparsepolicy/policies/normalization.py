"""Input standardisation fitted once on data and then frozen, saved with the network."""

from __future__ import annotations

import torch
from torch import nn

from sparsepolicy.policies._validation import check_int

__all__ = ["InputNormalizer"]


class InputNormalizer(nn.Module):
    """``x -> (x - mean) / std`` per feature, identity until :meth:`fit` is called.

    The statistics are buffers, so they are part of ``state_dict`` (checkpoints, safetensors)
    and never trained. Frozen statistics (not running ones) keep an off-policy learner's replay
    data meaning the same thing for the whole run.

    Args:
        n_features: Size of the last input axis.
        min_std: Floor on the fitted std, so a constant feature (e.g. ``mu`` on a one-point
            training grid) is centred but not blown up.
    """

    def __init__(self, n_features: int, min_std: float = 1e-2) -> None:
        super().__init__()
        n_features = check_int("n_features", n_features, 1)
        self.min_std = float(min_std)
        self.register_buffer("mean", torch.zeros(n_features))
        self.register_buffer("std", torch.ones(n_features))

    @torch.no_grad()
    def fit(self, x: torch.Tensor) -> None:
        """Set mean and std from samples ``(N, n_features)``, ``N >= 1``."""
        if x.ndim != 2 or x.shape[1] != self.mean.shape[0] or x.shape[0] < 1:
            raise ValueError(
                f"fit needs samples of shape (N >= 1, {self.mean.shape[0]}); got {tuple(x.shape)}"
            )
        x = x.to(self.mean.dtype)
        self.mean.copy_(x.mean(dim=0))
        self.std.copy_(x.std(dim=0, correction=0).clamp_min(self.min_std))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``(..., n_features) -> (..., n_features)``."""
        return (x - self.mean) / self.std
