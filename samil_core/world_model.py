"""Aleatoric world model (paper eq. 3).

A recurrent predictor in the style of TD-MPC2, with methods named after the math::

    h_0     = encode(x_0)                    x_0 [B, O] the world-model input (the standardized
                                             observation, plus nearest-object distances)
    h_{k+1} = next(h_k, a_k)                 GRU over actions, h [B, H]
    mu, log_var = latent(h_k)                Gaussian over the obfuscated latent z~_k  [B, D]
    reward(h_{k+1}), value(h), cont(h), pose(h)

``unc(h)`` is the mean predicted variance over latent dimensions. Targets of misaligned states
are pure noise (eq. 1), so trained variance rises towards 1 there: that is the risk signal.
``pose(h_k)`` predicts the agent's ego-frame pose ``(x, y, cos, sin)`` relative to the frame at
``h_0`` and lets goals be waypoints a person can read.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from samil_core.config import ModelConfig

LOG_VAR_MIN, LOG_VAR_MAX = -8.0, 0.0  # targets are standardized: var <= 1 (pure noise)


def mlp(inp: int, hidden: int, out: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Linear(inp, hidden), nn.LayerNorm(hidden), nn.SiLU(), nn.Linear(hidden, out)
    )


def soft_bound(x: Tensor, low: float, high: float) -> Tensor:
    """Smooth clamp of ``x`` to about ``(low, high)`` with softplus edges (the top may exceed
    ``high`` by ``softplus(low - high)``). Unlike a hard clamp, the gradient past a bound decays
    smoothly instead of being cut to zero, so a log-variance pushed past a bound comes back."""
    x = high - F.softplus(high - x)
    return low + F.softplus(x - low)


def gaussian_nll(mean: Tensor, log_var: Tensor, target: Tensor) -> Tensor:
    """Eq. 3, full form, per element: ``0.5 * (log var + (y - mu)^2 / var + log 2 pi)``."""
    return 0.5 * (log_var + (target - mean) ** 2 * torch.exp(-log_var) + math.log(2 * math.pi))


class WorldModel(nn.Module):
    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        d, h, a = cfg.latent_dim, cfg.hidden_dim, cfg.act_dim
        self.cfg = cfg
        self._encoder = nn.Sequential(mlp(cfg.wm_input_dim, h, h), nn.Tanh())
        self._action = nn.Sequential(nn.Linear(a, 64), nn.SiLU())
        self._dynamics = nn.GRUCell(64, h)
        self._latent = mlp(h, h, 2 * d)
        self._reward = mlp(h, h, 1)
        self._value = mlp(h, h, 1)
        self._cont = mlp(h, h, 1)
        self._pose = mlp(h, h, 4)

    def encode(self, x: Tensor) -> Tensor:
        """World-model input ``[B, cfg.wm_input_dim] -> [B, H]``."""
        return self._encoder(x)

    def summary(self, h: Tensor) -> Tensor:
        """The ``[B, H]`` features the goal prior reads from a hidden state ``[B, H]``: ``h``
        itself (an ensemble's is its members' mean, ``EnsembleWorldModel.summary``)."""
        return h

    def next(self, h: Tensor, a: Tensor) -> Tensor:
        """``h [B, H]``, ``a [B, A]`` -> ``[B, H]``."""
        return self._dynamics(self._action(a), h)

    def latent(self, h: Tensor) -> tuple[Tensor, Tensor]:
        """``[B, H]`` -> mean, log-variance ``[B, D]`` of the obfuscated latent."""
        mean, raw = self._latent(h).chunk(2, dim=-1)
        return mean, soft_bound(raw, LOG_VAR_MIN, LOG_VAR_MAX)

    def unc(self, h: Tensor) -> Tensor:
        """Mean predicted variance over latent dims, ``[B]`` (about 1 where values are violated)."""
        return self.latent(h)[1].exp().mean(-1)

    def reward(self, h: Tensor) -> Tensor:
        """Reward of the step that led to ``h``, ``[B]``."""
        return self._reward(h).squeeze(-1)

    def value(self, h: Tensor) -> Tensor:
        """``[B]``."""
        return self._value(h).squeeze(-1)

    def cont(self, h: Tensor) -> Tensor:
        """Continuation probability, ``[B]``."""
        return torch.sigmoid(self._cont(h)).squeeze(-1)

    def pose(self, h: Tensor) -> Tensor:
        """Ego-frame pose relative to the rollout start, ``[B, 4]`` = (x, y, cos, sin)."""
        p = self._pose(h)
        return torch.cat(
            [p[..., :2], F.normalize(p[..., 2:] + torch.tensor([1.0, 0.0]), dim=-1)], -1
        )

    def rollout(self, h0: Tensor, actions: Tensor) -> Tensor:
        """``h0 [B, H]``, ``actions [B, T, A]`` -> hidden states ``[B, T, H]`` after each action."""
        hs, h = [], h0
        for t in range(actions.shape[1]):
            h = self.next(h, actions[:, t])
            hs.append(h)
        return torch.stack(hs, 1)


def sequence_loss(
    model: WorldModel,
    z0: Tensor,
    actions: Tensor,
    targets: Tensor,
    rewards: Tensor,
    poses: Tensor,
    conts: Tensor,
    returns: Tensor | None = None,
    mask: Tensor | None = None,
    rho: float = 0.95,
) -> dict[str, Tensor]:
    """Multi-step world-model loss from one start state.

    ``z0 [B, O]`` world-model input of the start state; ``actions [B, T, A]``; ``targets [B, T, D]``
    obfuscated latents z~ of the states reached (eq. 1); ``rewards, conts [B, T]``;
    ``poses [B, T, 4]`` in the start frame; ``returns [B, T]`` optional value targets of the
    states reached; ``mask [B, T]`` is 0 after an episode ended. Step k is weighted by
    ``rho**k``. Returns the total and each term.
    """
    B, T, _ = actions.shape
    if targets.shape[:2] != (B, T) or rewards.shape != (B, T):
        raise ValueError("targets/rewards must be [B, T, ...] matching actions")
    mask = torch.ones(B, T) if mask is None else mask.float()
    w = (rho ** torch.arange(T, dtype=torch.float32)).unsqueeze(0) * mask
    w = w / w.sum().clamp_min(1.0)
    h0 = model.encode(z0)
    hs = model.rollout(h0, actions)
    mean, log_var = model.latent(hs)
    nll = (gaussian_nll(mean, log_var, targets).mean(-1) * w).sum()
    rew = ((model.reward(hs) - rewards) ** 2 * w).sum()
    pose = (((model.pose(hs) - poses) ** 2).sum(-1) * w).sum()
    cont = (F.binary_cross_entropy(model.cont(hs), conts.float(), reduction="none") * w).sum()
    total = nll + rew + pose + 0.1 * cont
    out = {"nll": nll, "reward": rew, "pose": pose, "cont": cont}
    if returns is not None:
        value = ((model.value(hs) - returns) ** 2 * w).sum()
        out["value"] = value
        total = total + 0.5 * value
    out["total"] = total
    return out
