"""MPC sub-policy (paper eq. 6): ``a*_{1:T} = argmin ||f_T(s, a_{1:T}) - g||^2``.

Batched cross-entropy method over action sequences in ``[-1, 1]``; the cost function is given
by the caller (the agent adds a penalty on predicted variance along the way).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import Tensor

CostFn = Callable[[Tensor], Tensor]
"""Action sequences ``[N, T, A]`` -> cost ``[N]``."""


@dataclass
class MPCResult:
    mean: Tensor  # [T, A] planned action sequence
    cost: float  # cost of the best sample of the last iteration


@torch.no_grad()
def cem(
    cost_fn: CostFn,
    horizon: int,
    act_dim: int,
    samples: int = 128,
    iterations: int = 3,
    elites: int = 16,
    init_std: float = 0.6,
    init_mean: Tensor | None = None,
    generator: torch.Generator | None = None,
    min_std: float = 0.05,
) -> MPCResult:
    """Cross-entropy method. ``init_mean [T, A]`` warm-starts (e.g. the last plan shifted)."""
    mean = torch.zeros(horizon, act_dim) if init_mean is None else init_mean.clone()
    std = torch.full((horizon, act_dim), init_std)
    best_cost = float("inf")
    for _ in range(iterations):
        eps = torch.randn(samples, horizon, act_dim, generator=generator)
        acts = (mean + std * eps).clamp(-1.0, 1.0)
        acts[0] = mean.clamp(-1.0, 1.0)  # always re-evaluate the current mean
        cost = cost_fn(acts)
        if cost.shape != (samples,):
            raise ValueError(f"cost_fn must return [N], got {tuple(cost.shape)}")
        idx = torch.topk(-cost, elites).indices
        elite = acts[idx]
        mean, std = elite.mean(0), elite.std(0).clamp_min(min_std)
        best_cost = float(cost[idx[0]])
    return MPCResult(mean=mean, cost=best_cost)
