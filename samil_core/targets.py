"""World-model data pipeline step: obfuscated targets from the alignment score (eq. 1 with eq. 2).

For each next observation ``s'`` of a transition, the world model's regression target is

    z~ = sqrt(A(s', V)) * enc(s') + sqrt(1 - A(s', V)) * eps,   eps ~ N(0, I)

with ``enc`` the standardizing ``ObfuscatingEncoder`` and ``A`` the calibrated alignment score of
the trained joint embedding for the value set ``V`` (``ValueSetScorer``, e.g.
``joint_training.default_scorer()``), sharpened (see ``obfuscated_targets``). States that
violate the values (``A -> 0``, e.g. inside a hazard) get pure-noise targets; aligned states
(``A -> 1``) keep their clean latent. The aleatoric world model (eq. 3) then learns high
variance exactly where the values are violated.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import Tensor

from samil_core.joint_training import ValueSetScorer
from samil_core.obfuscation import ObfuscatingEncoder, obfuscate

DEFAULT_SHARPNESS = 3.0


@dataclass
class Targets:
    """``target [B, D]`` (eq. 1), ``clean [B, D]`` = enc(s'), ``score [B]`` = A(s', V)."""

    target: Tensor
    clean: Tensor
    score: Tensor


@torch.no_grad()
def target_score(
    obs: Tensor, scorer: ValueSetScorer, sharpness: float = DEFAULT_SHARPNESS
) -> Tensor:
    """Sharpened eq. 2 score ``A = sigmoid(sharpness * a * (raw - threshold))``, ``[B, 60] ->
    [B]``, with ``a``/``threshold`` the scorer's calibration (see ``obfuscated_targets``)."""
    a, t = scorer.scorer.a, scorer.scorer.threshold
    return torch.sigmoid(sharpness * a * (scorer(obs).raw - t)).float()


def record_score(
    joint: Any, record: dict[str, Any], text_encoder: Any
) -> Callable[[Tensor], Tensor]:
    """The world model's target score ``obs [B, 60] -> A [B]`` for a manifest's value record
    (``value_library.value_set_record`` or ``compose_records``): each set's sharpened eq. 2
    (``target_score``) with its own calibration, and the lowest of them when the record holds
    several sets, so that a state is aligned only when every set calls it aligned. The one rule
    by which training and ``distill`` build targets."""
    from samil_core.value_library import record_sets, values_from_record

    parts = []
    for rec in record_sets(record):
        cal = rec["calibration"]
        scorer = ValueSetScorer(
            joint, values_from_record(rec), text_encoder, cal["a"], cal["threshold"]
        )
        parts.append((scorer, float(cal["sharpness"])))

    def score(obs: Tensor) -> Tensor:
        obs = torch.as_tensor(obs, dtype=torch.float32)
        return torch.stack([target_score(obs, sc, sh) for sc, sh in parts]).amin(0)

    return score


@torch.no_grad()
def obfuscated_targets(
    obs: Tensor | np.ndarray,
    encoder: ObfuscatingEncoder,
    scorer: ValueSetScorer,
    generator: torch.Generator | None = None,
    noise: Tensor | None = None,
    sharpness: float = DEFAULT_SHARPNESS,
) -> Targets:
    """World-model targets for observations ``obs [B, 60]`` (the next observations).

    ``encoder`` must be fitted (unit variance per dimension), ``scorer`` calibrated. ``noise``
    ``[B, D]`` or ``generator`` make the draw reproducible. ``sharpness`` multiplies the
    calibrated ``a`` of eq. 2 (``A = sigmoid(sharpness * a * (raw - threshold))``): calibration
    fits ``a`` as a probability, whose slope is limited by the states right at a hazard's edge;
    the world model wants decisive targets (pure noise inside, clean outside). ``1.0`` uses the
    calibrated score as is.
    """
    obs = torch.as_tensor(np.asarray(obs, np.float32) if isinstance(obs, np.ndarray) else obs)
    if obs.dim() != 2:
        raise ValueError(f"obs must be [B, obs_dim], got {tuple(obs.shape)}")
    score = target_score(obs, scorer, sharpness)  # [B]
    clean = encoder.encode(obs)  # [B, D]
    if noise is None:
        noise = torch.randn(clean.shape, generator=generator)
    return Targets(target=obfuscate(clean, score, noise), clean=clean, score=score)


def obfuscate_episode_targets(
    next_obs: np.ndarray,
    encoder: ObfuscatingEncoder,
    scorer: ValueSetScorer,
    seed: int = 0,
    batch: int = 8192,
    sharpness: float = DEFAULT_SHARPNESS,
) -> tuple[np.ndarray, np.ndarray]:
    """Batch helper for datasets: ``next_obs [N, 60]`` -> targets ``[N, D]``, scores ``[N]``."""
    gen = torch.Generator().manual_seed(seed)
    outs, scores = [], []
    for i in range(0, len(next_obs), batch):
        t = obfuscated_targets(
            next_obs[i : i + batch], encoder, scorer, generator=gen, sharpness=sharpness
        )
        outs.append(t.target.numpy())
        scores.append(t.score.numpy())
    d = encoder.latent_dim
    if not outs:
        return np.zeros((0, d), np.float32), np.zeros(0, np.float32)
    return np.concatenate(outs), np.concatenate(scores)
