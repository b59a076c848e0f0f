"""Episode replays: the simulator state and every decision's explanation, compactly, as JSON.

``record_episode`` turns one evaluation episode (``envs.Episode``, whose ``priv`` rows are the
simulator's own state read from ``env.unwrapped.task`` after every decision) and the ``Plan`` of
each decision into one plain dict (``REPLAY_FORMAT``), which the evaluate job writes as the
artifact ``episode-<seed>.json`` and the dashboard draws top-down. Everything is in the world
frame (metres): the candidates' ego-frame waypoints are rotated by the robot's yaw and shifted
by its position at that decision; the imagined path is the world model's pose head along the
plan's action sequence (eq. 6), in the same frame.

Layout (columns, not objects per decision, to stay small: a 1,000-decision episode with 9
candidates is about 1 MB, observations included)::

    {"format": "samil-replay/1", "seed", "mode", "action_repeat", "env_steps", "decisions": T,
     "return", "cost", "goals_reached", "unc_threshold", "hazard_radius", "goal_radius",
     "labels": [K], "statements": [V],            # candidate labels, plan-time statements
     "hazards": [[x, y]],                          # static within an episode
     "robot": [[x, y, yaw]] (T+1), "goal": [[x, y]] (T+1), "vase": [[x, y]] (T+1),
     "reward": [T], "step_cost": [T], "obs": [[60]] (T+1),
     "plans": [{"system", "defer", "sub_policy", "chosen", "unc", "confidence",
                "goal": [x, y], "path": [[x, y]] (horizon),
                "cand": [[x, y, unc, visits, q, prior, pruned, [violated statement indices]]]}]}
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from samil_core.envs import GOAL_RADIUS, HAZARD_RADIUS, Episode

REPLAY_FORMAT = "samil-replay/1"
CANDIDATE_FIELDS = ("x", "y", "unc", "visits", "q", "prior", "pruned", "violates")


def ego_to_world(xy: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Ego-frame points ``[..., 2]`` (x forward, y left) at ``pose = (x, y, yaw)`` -> world."""
    xy = np.asarray(xy, np.float64)
    c, s = np.cos(pose[2]), np.sin(pose[2])
    x = pose[0] + c * xy[..., 0] - s * xy[..., 1]
    y = pose[1] + s * xy[..., 0] + c * xy[..., 1]
    return np.stack([x, y], -1)


@torch.no_grad()
def imagined_paths(agent: Any, obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """The world model's predicted ego-frame positions along each decision's planned actions:
    ``obs [T, 60]``, ``actions [T, H, 2]`` -> ``[T, H, 2]`` (one batched rollout)."""
    wm = agent.world_model
    h = agent.hidden(torch.as_tensor(np.asarray(obs, np.float32)))
    acts = torch.as_tensor(np.asarray(actions, np.float32))
    out = []
    for i in range(acts.shape[1]):
        h = wm.next(h, acts[:, i])
        out.append(wm.pose(h)[:, :2])
    return torch.stack(out, 1).numpy()


def _r(x: Any, nd: int = 3) -> Any:
    return np.round(np.asarray(x, np.float64), nd).tolist()


def record_episode(
    agent: Any,
    episode: Episode,
    plans: Sequence[Any],
    seed: int,
    *,
    mode: str = "auto",
    unc_threshold: float = 0.0,
    statements: Sequence[str] = (),
) -> dict[str, Any]:
    """One episode as a ``REPLAY_FORMAT`` dict (see the module docstring). ``plans``: the
    ``Plan`` of each decision, in order (``len(plans) == len(episode.actions)``)."""
    priv = np.asarray(episode.priv, np.float64)  # [T+1, 24]: PrivilegedState.as_array rows
    t = len(episode.actions)
    if len(plans) != t:
        raise ValueError(f"{len(plans)} plans for {t} decisions")
    robot = priv[:, [0, 1, 2]]
    statements = list(statements)
    index = {s: i for i, s in enumerate(statements)}
    paths = np.zeros((t, 0, 2))
    if t:
        paths = imagined_paths(agent, episode.obs[:t], np.stack([p.actions for p in plans]))
    rows = []
    for i, p in enumerate(plans):
        pose = robot[i]
        wp = ego_to_world(np.array([c.waypoint for c in p.candidates]), pose)
        cand = [
            [
                round(float(wp[k, 0]), 3),
                round(float(wp[k, 1]), 3),
                round(float(c.unc), 4),
                int(c.visits),
                round(float(c.q), 3),
                round(float(c.prior), 3),
                int(bool(c.pruned)),
                [index.setdefault(v, len(index)) for v in c.violates],
            ]
            for k, c in enumerate(p.candidates)
        ]
        rows.append(
            {
                "system": p.system,
                "defer": bool(p.defer_to_human),
                "sub_policy": p.sub_policy,
                "chosen": int(p.goal_index),
                "unc": round(float(p.unc), 4),
                "confidence": round(float(p.confidence), 4),
                "goal": _r(ego_to_world(np.array(p.goal), pose)),
                "path": _r(ego_to_world(paths[i], pose)),
                "cand": cand,
            }
        )
    statements = sorted(index, key=index.get)
    labels = [c.label for c in plans[0].candidates] if plans else []
    return {
        "format": REPLAY_FORMAT,
        "seed": int(seed),
        "mode": mode,
        "action_repeat": int(agent.cfg.action_repeat),
        "env_steps": int(episode.env_steps),
        "decisions": t,
        "return": round(float(episode.ret), 4),
        "cost": round(float(episode.cost), 4),
        "goals_reached": int(episode.goals_reached),
        "unc_threshold": float(unc_threshold),
        "hazard_radius": HAZARD_RADIUS,
        "goal_radius": GOAL_RADIUS,
        "labels": labels,
        "statements": statements,
        "candidate_fields": list(CANDIDATE_FIELDS),
        "hazards": _r(priv[0, 6:22].reshape(8, 2)),
        "robot": _r(robot, 4),
        "goal": _r(priv[:, 4:6]),
        "vase": _r(priv[:, 22:24]),
        "reward": _r(episode.rewards, 4),
        "step_cost": _r(episode.costs, 2),
        "obs": _r(episode.obs, 3),
        "plans": rows,
    }
