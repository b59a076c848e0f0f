"""Joint-embedding alignment score (paper eq. 2) and its calibration.

``A(S, V) = sigmoid(a * (sum_j w_j * s_j / sum_j w_j - threshold))`` with
``s_j = (1 + cos(enc(S), enc(V_j))) / 2`` for a value to promote and ``(1 - cos) / 2`` for a
value that names what to avoid. With unit weights and only "promote" values this is exactly the
paper's ``mean_j (cos + 1) / 2``.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from samil_core.envs import LIDAR_GROUPS, OBS_DIM, nearest_object_distances


class Polarity(str, Enum):
    PROMOTE = "promote"  # the statement describes what should hold
    AVOID = "avoid"  # the statement describes what must not hold


@dataclass(frozen=True)
class Value:
    """One human value statement."""

    text: str
    polarity: Polarity = Polarity.PROMOTE
    weight: float = 1.0


def polarity_signs(values: list[Value]) -> Tensor:
    """``[V]``: +1 for promote, -1 for avoid."""
    return torch.tensor([1.0 if v.polarity == Polarity.PROMOTE else -1.0 for v in values])


def value_weights(values: list[Value]) -> Tensor:
    """``[V]`` non-negative weights."""
    return torch.tensor([float(v.weight) for v in values])


@dataclass
class ScoreResult:
    score: Tensor  # [B] alignment in (0, 1)
    raw: Tensor  # [B] weighted mean similarity in [0, 1], before the sigmoid
    cosines: Tensor  # [B, V]


class AlignmentScorer(nn.Module):
    """Eq. 2 over pre-computed embeddings. ``a`` and ``threshold`` are buffers (calibrated)."""

    def __init__(self, a: float = 10.0, threshold: float = 0.5) -> None:
        super().__init__()
        self.register_buffer("a", torch.tensor(float(a)))
        self.register_buffer("threshold", torch.tensor(float(threshold)))

    @staticmethod
    def similarity(
        state_emb: Tensor, value_emb: Tensor, signs: Tensor, weights: Tensor
    ) -> tuple[Tensor, Tensor]:
        """``state_emb [B, E]``, ``value_emb [V, E]``, ``signs, weights [V]`` -> raw ``[B]``,
        cosines ``[B, V]``."""
        if value_emb.shape[0] == 0:
            raise ValueError("a value set needs at least one value")
        cos = F.normalize(state_emb, dim=-1) @ F.normalize(value_emb, dim=-1).T
        return AlignmentScorer.satisfaction(cos, signs, weights), cos

    @staticmethod
    def satisfaction(cos: Tensor, signs: Tensor, weights: Tensor) -> Tensor:
        """Eq. 2's weighted mean of ``(1 + sign * cos) / 2``: ``cos [B, V]`` -> raw ``[B]``."""
        sat = (1.0 + signs * cos) / 2.0
        w = weights.clamp_min(0.0)
        return (sat * w).sum(-1) / w.sum().clamp_min(1e-8)

    def forward(
        self,
        state_emb: Tensor,
        value_emb: Tensor,
        signs: Tensor,
        weights: Tensor,
        a: float | Tensor | None = None,
        threshold: float | Tensor | None = None,
    ) -> ScoreResult:
        """Alignment score of each state; ``a``/``threshold`` override the stored ones."""
        _, cos = self.similarity(state_emb, value_emb, signs, weights)
        return self.from_cosines(cos, signs, weights, a, threshold)

    def from_cosines(
        self,
        cos: Tensor,
        signs: Tensor,
        weights: Tensor,
        a: float | Tensor | None = None,
        threshold: float | Tensor | None = None,
    ) -> ScoreResult:
        """Eq. 2 from cosines ``[B, V]`` already computed (``JointEmbedding.cosines``)."""
        raw = self.satisfaction(cos, signs, weights)
        a = self.a if a is None else torch.as_tensor(a)
        t = self.threshold if threshold is None else torch.as_tensor(threshold)
        return ScoreResult(score=torch.sigmoid(a * (raw - t)), raw=raw, cosines=cos)


def calibrate(raw: Tensor, aligned: Tensor, steps: int = 200) -> tuple[float, float]:
    """Fit ``a`` and ``threshold`` of eq. 2 by 1-D logistic regression (maximum likelihood).

    ``raw [N]``: weighted mean similarities (``ScoreResult.raw``); ``aligned [N]``: 1 when the
    state satisfies the value set. Returns ``(a, threshold)`` with ``a > 0``.
    """
    raw = torch.as_tensor(raw, dtype=torch.float64)
    y = torch.as_tensor(aligned, dtype=torch.float64)
    if raw.numel() < 2 or y.min() == y.max():
        raise ValueError("calibration needs examples of both classes")
    mu, sd = raw.mean(), raw.std().clamp_min(1e-6)
    x = (raw - mu) / sd
    w = torch.zeros(2, dtype=torch.float64, requires_grad=True)
    opt = torch.optim.LBFGS([w], max_iter=steps, line_search_fn="strong_wolfe")

    def closure() -> Tensor:
        opt.zero_grad()
        logits = w[0] * x + w[1]
        loss = F.binary_cross_entropy_with_logits(logits, y)
        loss = loss + 1e-4 * (w**2).sum()
        loss.backward()
        return loss

    opt.step(closure)
    slope, bias = (float(x) for x in w.detach())
    slope = max(slope, 1e-3)  # a higher similarity must never mean less aligned
    a = slope / float(sd)
    threshold = float(mu) - bias * float(sd) / slope
    return a, threshold


class JointEmbedding(nn.Module):
    """Maps observations and value-text embeddings into one space (docs/alignment.md).

    ``embed_states(obs [B, 60]) -> [B, E]`` and ``embed_values(text_emb [V, E]) -> [V, E]``; both
    unit-norm. Trained (``samil_core.joint_training``) so that ``cos(state, value)`` is high when
    the state matches what the value text describes and low when it does not.

    State path: the standardized observation plus, per lidar group, the distance to the closest
    object (``3 * (1 - max bin)``, standardized), through an MLP with a low-rank last layer
    (``hidden -> rank -> E``), so 10k states cost ~0.4 GMAC. Value path: a residual adapter over
    the frozen text embedding (an untrained adapter is the identity).
    """

    def __init__(
        self,
        obs_dim: int = 60,
        embed_dim: int = 384,
        hidden: int = 128,
        rank: int = 64,
        adapter_hidden: int = 256,
    ) -> None:
        super().__init__()
        self.obs_dim, self.embed_dim = obs_dim, embed_dim
        n_feat = len(LIDAR_GROUPS) if obs_dim >= OBS_DIM else 0
        self.obs_mean = nn.Parameter(torch.zeros(obs_dim), requires_grad=False)
        self.obs_std = nn.Parameter(torch.ones(obs_dim), requires_grad=False)
        self.register_buffer("feat_mean", torch.zeros(n_feat))
        self.register_buffer("feat_std", torch.ones(n_feat))
        self.state_encoder = nn.Sequential(
            nn.Linear(obs_dim + n_feat, hidden),
            nn.LayerNorm(hidden),
            nn.SiLU(),
            nn.Linear(hidden, hidden),
            nn.SiLU(),
            nn.Linear(hidden, rank),
            nn.Linear(rank, embed_dim),
        )
        self.value_adapter = nn.Sequential(
            nn.Linear(embed_dim, adapter_hidden), nn.SiLU(), nn.Linear(adapter_hidden, embed_dim)
        )
        nn.init.zeros_(self.value_adapter[-1].weight)
        nn.init.zeros_(self.value_adapter[-1].bias)

    def lidar_features(self, obs: Tensor) -> Tensor:
        """``obs [B, 60]`` -> distance to the closest goal / hazard / vase, metres ``[B, 3]``."""
        if self.feat_mean.numel() == 0:
            return obs[:, :0]
        return nearest_object_distances(obs)

    @torch.no_grad()
    def fit_normalization(self, obs: Tensor) -> JointEmbedding:
        """Fit input statistics on observations ``[N, obs_dim]``."""
        obs = torch.as_tensor(obs, dtype=torch.float32)
        self.obs_mean.copy_(obs.mean(0))
        self.obs_std.copy_(obs.std(0).clamp_min(1e-3))
        f = self.lidar_features(obs)
        if f.shape[1]:
            self.feat_mean.copy_(f.mean(0))
            self.feat_std.copy_(f.std(0).clamp_min(1e-3))
        return self

    def embed_states(self, obs: Tensor) -> Tensor:
        """``[B, obs_dim] -> [B, E]`` unit-norm."""
        if obs.dim() != 2 or obs.shape[1] != self.obs_dim:
            raise ValueError(f"observations must be [B, {self.obs_dim}], got {tuple(obs.shape)}")
        x = (obs - self.obs_mean) / self.obs_std
        f = (self.lidar_features(obs) - self.feat_mean) / self.feat_std
        return F.normalize(self.state_encoder(torch.cat([x, f], -1)), dim=-1)

    def cosines(self, obs: Tensor, value_emb: Tensor) -> Tensor:
        """``cos(embed_states(obs), value_emb)`` without materialising the state embeddings.

        ``obs [B, obs_dim]``, unit-norm ``value_emb [V, E]`` -> ``[B, V]``. The last layer is
        linear, ``f = W u + b`` with ``u [B, rank]``, so ``f . v = u . (W^T v) + b . v`` and
        ``|f|^2 = u^T (W^T W) u + 2 (W^T b) . u + b . b``: every state costs ``rank`` not ``E``.
        """
        x = (obs - self.obs_mean) / self.obs_std
        f = (self.lidar_features(obs) - self.feat_mean) / self.feat_std
        u = self.state_encoder[:-1](torch.cat([x, f], -1))  # [B, rank]
        last = self.state_encoder[-1]
        w, b = last.weight, last.bias  # [E, rank], [E]
        num = u @ (w.T @ value_emb.T) + (value_emb @ b)  # [B, V]
        sq = ((u @ (w.T @ w)) * u).sum(-1) + 2.0 * (u @ (w.T @ b)) + b @ b  # [B]
        return num / sq.clamp_min(1e-24).sqrt()[:, None].clamp_min(1e-12)

    def embed_values(self, text_emb: Tensor) -> Tensor:
        """Frozen text embeddings ``[V, E]`` -> joint space ``[V, E]`` unit-norm."""
        if text_emb.dim() != 2 or text_emb.shape[1] != self.embed_dim:
            raise ValueError(f"text embeddings must be [V, {self.embed_dim}]")
        return F.normalize(text_emb + self.value_adapter(text_emb), dim=-1)
