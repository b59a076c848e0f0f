"""ShieldPPO, the baseline this project trains itself, at the same env-step budget as SAMIL.

PPO, PPO-Lagrangian and CPO come from OmniSafe 0.5.0 (``scripts/train_omnisafe.py``).
``train(ShieldArgs(...)) -> metrics`` trains a run; ``load(path)`` is its deterministic
evaluation policy from a run's ``policy.pt``.
"""

from __future__ import annotations

from samil_core.baselines.shield import ShieldArgs, train
from samil_core.baselines.shield import load_shielded_policy as load

ALGOS = ("shield_ppo",)  # run directories <root>/<algo>/seed<S>

__all__ = ["ALGOS", "ShieldArgs", "load", "train"]
