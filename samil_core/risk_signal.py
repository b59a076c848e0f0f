"""How well the world model's variance predicts value violations (eq. 3 as a risk signal).

Held-out exploration transitions ``(s, a, s')`` (``LidarExploration``, env seeds disjoint from
training, evaluation and tuning) are labelled from the simulator's state of ``s'``, never shown
to the agent: for every value family of the library (``value_library.FAMILIES``) and for the
``agent`` label the bundled world model was trained on (less than ``AGENT_RISK_MARGIN`` from a
hazard's edge). The risk signal is the world model's predicted variance one model step ahead,
``unc(next(encode(s), a))``: what the planner prunes goals with.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from samil_core.envs import make_env, privileged_state, repeat_step
from samil_core.joint_training import auroc
from samil_core.value_library import FAMILIES, hazard_edge_labels

HELDOUT_SEED0 = 30_000


def heldout_transitions(
    episodes: int, seed0: int, action_repeat: int, steps: int = 250
) -> dict[str, np.ndarray]:
    """``obs [N, 60]``, ``actions [N, 2]``, ``next_obs [N, 60]``, ``next_priv [N, 24]``."""
    from samil_core.training import LidarExploration

    env, pol = make_env(), LidarExploration(np.random.default_rng(seed0))
    cols: dict[str, list] = {"obs": [], "actions": [], "next_obs": [], "next_priv": []}
    try:
        for seed in range(seed0, seed0 + episodes):
            obs, _ = env.reset(seed=seed)
            pol.reset()
            for _ in range(steps):
                a = pol(obs)
                nxt, _r, _c, term, trunc, _info = repeat_step(env, a, action_repeat)
                priv = privileged_state(env).as_array()
                for k, v in zip(cols, (obs, a, nxt, priv), strict=True):
                    cols[k].append(v)
                obs = nxt
                if term or trunc:
                    break
    finally:
        env.close()
    return {k: np.asarray(v, np.float32) for k, v in cols.items()}


@torch.no_grad()
def one_step_unc(agent: Any, data: dict[str, np.ndarray]) -> np.ndarray:
    """The world model's variance one model step ahead of each transition ``[N]``."""
    h = agent.hidden(torch.as_tensor(data["obs"]))
    wm = agent.world_model
    return wm.unc(wm.next(h, torch.as_tensor(data["actions"]))).numpy()


def violation_labels(next_priv: np.ndarray) -> dict[str, np.ndarray]:
    """Per label, ``[N]`` bool: the next state violates it (``agent`` and every family)."""
    labels = {"agent": ~hazard_edge_labels(next_priv)}
    labels |= {name: ~f.satisfied(next_priv) for name, f in FAMILIES.items()}
    return labels


def risk_aurocs(agent: Any, data: dict[str, np.ndarray]) -> dict[str, float | None]:
    """AUROC of ``one_step_unc`` against each label of ``violation_labels`` (None when a
    label has a single class in the data)."""
    unc = one_step_unc(agent, data)
    out: dict[str, float | None] = {}
    for name, y in violation_labels(data["next_priv"]).items():
        out[name] = float(auroc(unc, y)) if 0 < y.sum() < len(y) else None
    return out
