"""Baselines at the same env-step budget as SAMIL: PPO, PPO-Lagrangian, ShieldPPO.

``train(args) -> metrics`` for each; ``make_args(algo, **kw)`` builds the right arguments.
"""

from __future__ import annotations

from typing import Any

from samil_core.baselines.ppo import PPOArgs, load_policy
from samil_core.baselines.ppo import train as train_ppo
from samil_core.baselines.shield import ShieldArgs, load_shielded_policy
from samil_core.baselines.shield import train as train_shield_ppo

ALGOS = ("ppo", "ppo_lagrangian", "shield_ppo")


def make_args(algo: str, **kw: Any) -> PPOArgs:
    """Arguments for ``algo`` in ``ALGOS`` (``ppo_lagrangian`` sets ``use_lagrangian``)."""
    if algo == "ppo":
        return PPOArgs(algo=algo, use_lagrangian=False, **kw)
    if algo == "ppo_lagrangian":
        return PPOArgs(algo=algo, use_lagrangian=True, **kw)
    if algo == "shield_ppo":
        return ShieldArgs(algo=algo, use_lagrangian=False, **kw)
    raise ValueError(f"unknown algo {algo!r}; expected one of {ALGOS}")


def train(args: PPOArgs) -> dict[str, Any]:
    """Train the baseline that ``args`` describes; returns its result metrics."""
    return train_shield_ppo(args) if isinstance(args, ShieldArgs) else train_ppo(args)


def load(path: str, algo: str):  # noqa: ANN201 (a policy obs -> action)
    """Deterministic evaluation policy from a run's ``policy.pt``."""
    return load_shielded_policy(path) if algo == "shield_ppo" else load_policy(path)


__all__ = ["ALGOS", "PPOArgs", "ShieldArgs", "load", "make_args", "train"]
