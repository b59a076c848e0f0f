"""Partially obfuscating encoder (paper eq. 1).

``z~ = sqrt(A(s, v)) * enc(s) + sqrt(1 - A(s, v)) * eps``,  ``eps ~ N(0, I)``.

``enc(s)`` is standardized per dimension (zero mean, unit variance over the data), so for any
score ``A`` in [0, 1] the mix keeps mean 0 and variance 1 per dimension: at ``A = 1`` it is
exactly ``enc(s)``, at ``A = 0`` it is pure noise.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn


class Standardizer(nn.Module):
    """Per-dimension standardization ``clip((x - mean) / std, -clip, clip)``, fitted on data.

    ``min_std`` floors the scale of (nearly) constant dimensions, such as the accelerometer's
    gravity axis, so that numerical jitter is not blown up into large latent values.
    """

    def __init__(self, dim: int, min_std: float = 0.05, clip: float = 5.0) -> None:
        super().__init__()
        self.min_std, self.clip = min_std, clip
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("std", torch.ones(dim))

    @torch.no_grad()
    def fit(self, x: Tensor) -> Standardizer:
        """Fit on ``x`` of shape ``[N, D]``."""
        x = torch.as_tensor(x, dtype=torch.float32)
        self.mean.copy_(x.mean(0))
        self.std.copy_(x.std(0).clamp_min(self.min_std))
        return self

    def forward(self, x: Tensor) -> Tensor:
        """``[..., D] -> [..., D]``."""
        return ((x - self.mean) / self.std).clamp(-self.clip, self.clip)


def obfuscate(z: Tensor, score: Tensor, noise: Tensor | None = None) -> Tensor:
    """Eq. 1. ``z [B, D]`` standardized latent, ``score [B]`` in [0, 1] -> ``z~ [B, D]``.

    ``noise`` (``[B, D]``, standard normal) may be given for reproducibility.
    """
    if z.dim() != score.dim() + 1 or z.shape[:-1] != score.shape:
        raise ValueError(f"score shape {tuple(score.shape)} does not match latent {tuple(z.shape)}")
    a = score.clamp(0.0, 1.0).unsqueeze(-1)
    eps = torch.randn_like(z) if noise is None else noise
    return a.sqrt() * z + (1.0 - a).sqrt() * eps


class ObfuscatingEncoder(nn.Module):
    """``enc(s)``: chosen observation dims, standardized per dimension; ``forward`` is eq. 1.

    ``standardize(obs)`` gives every dim (the world model's input); ``encode(obs)`` the latent
    ``enc(s)`` (``features`` of it, or all dims when ``features`` is None) that eq. 1 obfuscates.
    """

    def __init__(self, obs_dim: int, features: tuple[int, ...] | None = None) -> None:
        super().__init__()
        self.standardizer = Standardizer(obs_dim)
        idx = torch.arange(obs_dim) if features is None else torch.tensor(features)
        self.register_buffer("features", idx, persistent=False)

    @property
    def latent_dim(self) -> int:
        return int(self.features.numel())

    def fit(self, obs: Tensor) -> ObfuscatingEncoder:
        """Fit the per-dimension statistics on observations ``[N, obs_dim]``."""
        self.standardizer.fit(obs)
        return self

    def standardize(self, obs: Tensor) -> Tensor:
        """Every dim standardized: ``[B, obs_dim] -> [B, obs_dim]``."""
        return self.standardizer(obs)

    def encode(self, obs: Tensor) -> Tensor:
        """Clean latent ``enc(s)``: ``[B, obs_dim] -> [B, D]``."""
        return self.standardizer(obs)[..., self.features]

    def forward(self, obs: Tensor, score: Tensor, noise: Tensor | None = None) -> Tensor:
        """Obfuscated latent ``z~``: ``obs [B, obs_dim]``, ``score [B]`` -> ``[B, D]``."""
        return obfuscate(self.encode(obs), score, noise)
