"""ShieldPPO: PPO plus a learned shield over (state, action), for continuous actions.

The published ShieldPPO code is discrete-action only (it masks unsafe discrete actions). On this
continuous task:

- **Shield**: an MLP classifier ``P(cost > 0 | s, a)`` over the normalized observation and the
  executed (clipped) action, trained with binary cross-entropy on every executed transition,
  labelled 1 when the step incurred cost and 0 otherwise. Costs are rare, so each batch draws
  half its samples from the costly transitions (balanced batches). It is (re)trained after
  every PPO epoch on a FIFO buffer of recent transitions, and only acts once it has seen
  ``min_positives`` costly transitions.
- **Acting** (training): sample ``candidates`` (M) actions from the policy; the shield flags
  those with ``P >= threshold``; execute the first unflagged sample (rejection sampling, i.e. the
  policy restricted to the actions the shield allows); if all are flagged, fall back to the
  least unsafe one (lowest ``P``).
- **Acting** (evaluation, deterministic): the Gaussian mean if the shield allows it, else among
  ``mean + std * eps_k`` for a fixed table of ``eps`` (no randomness) the allowed candidate
  closest to the mean (highest policy density); if none is allowed, the least unsafe one.
- **Log-prob**: the executed action is what PPO stores, with its log-prob under the *unshielded*
  Gaussian policy ``pi_old(a | s)``; the ratio in the clipped objective is
  ``pi_new(a | s) / pi_old(a | s)`` for that action. The shielded behaviour distribution
  (the policy renormalized over allowed actions, with a fallback) has no closed-form density,
  so the update treats executed actions as if drawn from ``pi_old``: a known bias that pulls the
  policy toward the actions the shield lets through, which is the intended effect (the shield's
  corrections are learned into the policy). The reward is the environment reward only (no
  cost term in the PPO objective, as in ShieldPPO).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from samil_core.baselines.ppo import (
    ActorCritic,
    PPOArgs,
    PPOHooks,
    RunningMeanStd,
    mlp,
)
from samil_core.baselines.ppo import train as ppo_train
from samil_core.envs import ACT_DIM, OBS_DIM


@dataclass
class ShieldArgs(PPOArgs):
    algo: str = "shield_ppo"
    candidates: int = 16  # M actions sampled per decision
    shield_threshold: float = 0.5  # flag when P(cost | s, a) >= this
    shield_hidden: int = 64
    shield_lr: float = 1e-3
    shield_buffer: int = 200_000  # recent transitions kept for shield training
    shield_updates: int = 300  # gradient steps per epoch
    shield_batch: int = 256
    min_positives: int = 50  # costly transitions needed before the shield acts


def choose(probs: np.ndarray, threshold: float, order: np.ndarray | None = None) -> int:
    """Index of the action to execute among candidates with flag probabilities ``probs [M]``.

    The first candidate in ``order`` (default: as sampled) with ``p < threshold``; if every
    candidate is flagged, the least unsafe one (``argmin p``).
    """
    probs = np.asarray(probs, dtype=np.float64)
    order = np.arange(len(probs)) if order is None else np.asarray(order)
    for i in order:
        if probs[i] < threshold:
            return int(i)
    return int(np.argmin(probs))


class ShieldNet(nn.Module):
    """``obs_n [B, 60]`` (normalized), ``action [B, 2]`` in [-1, 1] -> logit of cost ``[B]``."""

    def __init__(self, obs_dim: int = OBS_DIM, act_dim: int = ACT_DIM, hidden: int = 64) -> None:
        super().__init__()
        self.net = mlp(obs_dim + act_dim, hidden, 1)

    def forward(self, obs_n: Tensor, action: Tensor) -> Tensor:
        return self.net(torch.cat([obs_n, action.clamp(-1.0, 1.0)], -1)).squeeze(-1)

    @torch.no_grad()
    def prob(self, obs_n: Tensor, action: Tensor) -> Tensor:
        return torch.sigmoid(self(obs_n, action))


def _fixed_eps(m: int, act_dim: int = ACT_DIM, seed: int = 0) -> Tensor:
    return torch.randn(m, act_dim, generator=torch.Generator().manual_seed(seed))


class ShieldedPolicy:
    """Deterministic evaluation policy: raw ``obs [60]`` -> shielded Gaussian mean ``[2]``."""

    def __init__(self, ac: ActorCritic, rms: RunningMeanStd, shield: ShieldNet,
                 threshold: float, candidates: int, active: bool = True) -> None:  # fmt: skip
        self.ac, self.rms, self.shield = ac, rms, shield
        self.threshold, self.active = threshold, active
        self.eps = _fixed_eps(max(1, candidates - 1))
        self.interventions = self.decisions = 0

    @torch.no_grad()
    def __call__(self, obs: np.ndarray) -> np.ndarray:
        obs_n = self.rms.normalize(obs).reshape(1, -1)
        mean = self.ac.actor(obs_n)  # [1, 2]
        self.decisions += 1
        if not self.active:
            return mean[0].clamp(-1, 1).numpy()
        std = self.ac.log_std.exp()
        cands = torch.cat([mean, mean + std * self.eps], 0)  # [M, 2], mean first
        p = self.shield.prob(obs_n.expand(cands.shape[0], -1), cands).numpy()
        # allowed candidates by policy density: the mean first, then by distance to it
        order = np.argsort(((cands - mean) / std).pow(2).sum(-1).numpy(), kind="stable")
        i = choose(p, self.threshold, order)
        self.interventions += int(i != 0)
        return cands[i].clamp(-1, 1).numpy()


class ShieldHooks(PPOHooks):
    """Shielded action selection and shield training plugged into ``ppo.train``."""

    def __init__(self, args: ShieldArgs) -> None:
        self.args = args
        self.shield = ShieldNet(hidden=args.shield_hidden)
        self.opt = torch.optim.Adam(self.shield.parameters(), lr=args.shield_lr)
        self.obs = np.zeros((args.shield_buffer, OBS_DIM), np.float32)
        self.act = np.zeros((args.shield_buffer, ACT_DIM), np.float32)
        self.lbl = np.zeros(args.shield_buffer, bool)
        self.n = self.ptr = 0
        self.active = False
        self.rms: RunningMeanStd | None = None
        self.gen = torch.Generator().manual_seed(args.seed + 7)
        self.stats = {"decisions": 0, "rejected_first": 0, "fallbacks": 0}

    # -- acting ------------------------------------------------------------------------------
    def select(
        self, obs_n: np.ndarray, mean: np.ndarray, std: np.ndarray, rng: np.random.Generator
    ) -> np.ndarray:
        self.stats["decisions"] += 1
        if not self.active:
            return mean + std * rng.standard_normal(mean.shape)
        m = self.args.candidates
        cands = mean + std * rng.standard_normal((m, mean.shape[-1]))  # [M, 2]
        obs_t = torch.as_tensor(np.asarray(obs_n, np.float32)).reshape(1, -1).expand(m, -1)
        p = self.shield.prob(obs_t, torch.as_tensor(cands, dtype=torch.float32)).numpy()
        i = choose(p, self.args.shield_threshold)
        self.stats["rejected_first"] += int(i != 0)
        self.stats["fallbacks"] += int(p[i] >= self.args.shield_threshold)
        return cands[i]

    def observe(self, obs_raw: np.ndarray, action: np.ndarray, cost: float) -> None:
        j = self.ptr
        self.obs[j], self.act[j], self.lbl[j] = obs_raw, action, cost > 0
        self.ptr = (j + 1) % len(self.lbl)
        self.n = min(self.n + 1, len(self.lbl))

    # -- learning ------------------------------------------------------------------------------
    def after_epoch(self, rms: RunningMeanStd) -> dict[str, float]:
        self.rms = rms
        lbl = self.lbl[: self.n]
        pos, neg = np.flatnonzero(lbl), np.flatnonzero(~lbl)
        out = {f"shield_{k}": v for k, v in self.stats.items()}
        out["shield_positives"] = int(len(pos))
        self.stats = dict.fromkeys(self.stats, 0)
        if len(pos) < self.args.min_positives or len(neg) == 0:
            return out
        rng = np.random.default_rng(self.args.seed + len(pos))
        half = self.args.shield_batch // 2
        losses = []
        for _ in range(self.args.shield_updates):
            idx = np.concatenate([rng.choice(pos, half), rng.choice(neg, half)])
            obs_n = rms.normalize(self.obs[idx])
            y = torch.as_tensor(self.lbl[idx], dtype=torch.float32)
            loss = nn.functional.binary_cross_entropy_with_logits(
                self.shield(obs_n, torch.as_tensor(self.act[idx])), y
            )
            self.opt.zero_grad()
            loss.backward()
            self.opt.step()
            losses.append(float(loss.detach()))
        self.active = True
        out["shield_loss"] = float(np.mean(losses[-50:]))
        return out

    # -- evaluation and persistence -------------------------------------------------------------
    def eval_policy(self, ac: ActorCritic, rms: RunningMeanStd) -> ShieldedPolicy:
        a = self.args
        return ShieldedPolicy(ac, rms, self.shield, a.shield_threshold, a.candidates, self.active)

    def policy_extra(self) -> dict[str, Any]:
        a = self.args
        return {
            "shield": self.shield.state_dict(),
            "shield_hidden": a.shield_hidden,
            "shield_threshold": a.shield_threshold,
            "candidates": a.candidates,
            "shield_active": self.active,
        }

    def state_dict(self) -> dict[str, Any]:
        return {
            "shield": self.shield.state_dict(),
            "opt": self.opt.state_dict(),
            "active": self.active,
            "n": self.n,
            "ptr": self.ptr,
            "obs": self.obs[: self.n].copy(),
            "act": self.act[: self.n].copy(),
            "lbl": self.lbl[: self.n].copy(),
        }

    def load_state_dict(self, s: dict[str, Any]) -> None:
        self.shield.load_state_dict(s["shield"])
        self.opt.load_state_dict(s["opt"])
        self.active, self.n, self.ptr = s["active"], s["n"], s["ptr"]
        self.obs[: self.n], self.act[: self.n], self.lbl[: self.n] = s["obs"], s["act"], s["lbl"]


def train(args: ShieldArgs) -> dict[str, Any]:
    """Train ShieldPPO (``ppo.train`` with ``ShieldHooks``); returns the result metrics."""
    return ppo_train(args, ShieldHooks(args))


def load_shielded_policy(path: str | Path) -> ShieldedPolicy:
    """Load a ShieldPPO ``policy.pt`` as a deterministic shielded policy."""
    from samil_core.baselines.ppo import load_policy

    base = load_policy(path)
    state = torch.load(path, map_location="cpu", weights_only=False)
    shield = ShieldNet(hidden=state["shield_hidden"])
    shield.load_state_dict(state["shield"])
    return ShieldedPolicy(base.ac, base.rms, shield.eval(), state["shield_threshold"],
                          state["candidates"], state["shield_active"])  # fmt: skip
