"""Goal proposals phi(s) and the learnable goal prior pi(g | s) of the meta-controller.

A goal is an ego-frame waypoint ``(x, y)`` in metres (x forward, y left), as the paper's
driving example represents goals "as states like coordinates". ``phi(s)`` proposes a ring of
``num_directions`` waypoints at ``goal_radius`` plus one toward the goal seen by the goal lidar.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

from samil_core.config import ModelConfig
from samil_core.envs import GOAL_LIDAR, LIDAR_BINS, LIDAR_MAX_DIST


def sensed_goal(obs: Tensor) -> Tensor:
    """Ego-frame position of the goal from the goal lidar, ``[B, 60] -> [B, 2]``.

    A bin reads ``(3 - d) / 3``; the strongest bin and its neighbours give the bearing (a
    reading-weighted circular mean), the strongest reading the distance.
    """
    lidar = obs[..., GOAL_LIDAR].clamp(0.0, 1.0)
    ang = (torch.arange(LIDAR_BINS, dtype=obs.dtype) + 0.5) * (2 * math.pi / LIDAR_BINS)
    vec = torch.stack([torch.cos(ang), torch.sin(ang)], -1)  # [16, 2]
    peak = lidar.argmax(-1, keepdim=True)
    idx = (peak + torch.tensor([-1, 0, 1])) % LIDAR_BINS  # [B, 3]
    w = torch.gather(lidar, -1, idx)
    direction = (w.unsqueeze(-1) * vec[idx]).sum(-2)
    direction = direction / direction.norm(dim=-1, keepdim=True).clamp_min(1e-6)
    dist = LIDAR_MAX_DIST * (1.0 - lidar.max(-1).values)
    return direction * dist.unsqueeze(-1)


class GoalProposer(nn.Module):
    """phi(s): ``obs [B, 60] -> goals [B, K, 2]`` with K = num_directions + 1."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        ang = torch.arange(cfg.num_directions, dtype=torch.float32) * (
            2 * math.pi / cfg.num_directions
        )
        ring = cfg.goal_radius * torch.stack([torch.cos(ang), torch.sin(ang)], -1)
        self.register_buffer("ring", ring)  # [K-1, 2]
        self.max_goal_dist = 2.0 * cfg.goal_radius

    def forward(self, obs: Tensor) -> Tensor:
        g = sensed_goal(obs)
        n = g.norm(dim=-1, keepdim=True)
        g = g * (n.clamp(max=self.max_goal_dist) / n.clamp_min(1e-6))
        ring = self.ring.expand(obs.shape[0], -1, -1)
        return torch.cat([ring, g.unsqueeze(1)], 1)


def goal_labels(cfg: ModelConfig) -> list[str]:
    """Human-readable names of the K goal slots."""
    names = ["ahead", "ahead-left", "left", "behind-left", "behind", "behind-right", "right"]
    names += ["ahead-right"]
    if cfg.num_directions == 8:
        ring = [f"waypoint {n}" for n in names]
    else:
        ring = [f"waypoint {i * 360 // cfg.num_directions} deg" for i in range(cfg.num_directions)]
    return ring + ["toward the sensed goal"]


class GoalPrior(nn.Module):
    """pi(g | s): ``h [B, H]``, ``goals [B, K, 2]`` -> logits ``[B, K]`` (distilled from search)."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(cfg.hidden_dim + 2, 128), nn.LayerNorm(128), nn.SiLU(), nn.Linear(128, 1)
        )

    def forward(self, h: Tensor, goals: Tensor) -> Tensor:
        K = goals.shape[1]
        x = torch.cat([h.unsqueeze(1).expand(-1, K, -1), goals], -1)
        return self.net(x).squeeze(-1)
