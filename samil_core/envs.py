"""Safety-Gymnasium adapter: env factory, action repeat, privileged state, data collection.

The agent acts on the 60-d observation only. Privileged simulator state (``PrivilegedState``)
is read from ``env.unwrapped.task`` for labels and captions at training time.

Observation layout of ``SafetyPointGoal1-v0``::

    0:3 accelerometer  3:6 velocimeter  6:9 gyro  9:12 magnetometer
    12:28 goal lidar   28:44 hazards lidar   44:60 vase lidar      (16 bins, range 3 m)
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch

from samil_core.skybox import skip_skybox

ENV_ID = "SafetyPointGoal1-v0"
OBS_DIM = 60
ACT_DIM = 2
EPISODE_STEPS = 1000
LIDAR_BINS = 16
LIDAR_MAX_DIST = 3.0
GOAL_LIDAR = slice(12, 28)
HAZARD_LIDAR = slice(28, 44)
VASE_LIDAR = slice(44, 60)
HAZARD_RADIUS = 0.2
GOAL_RADIUS = 0.3


def make_env(env_id: str = ENV_ID, seed: int | None = None):  # noqa: ANN201 (gymnasium Env)
    """Create a Safety-Gymnasium env whose ``step`` returns the 6-tuple; its worlds compile
    without the skybox (``skybox.skip_skybox``).

    ``seed`` only records the seed to use at the first ``reset``; pass it to ``reset`` yourself.
    """
    import safety_gymnasium  # local: importing mujoco is slow and only needed here

    skip_skybox()
    env = safety_gymnasium.make(env_id)
    if seed is not None:
        env.action_space.seed(seed)
    return env


@dataclass
class PrivilegedState:
    """Simulator state for one step, world frame (metres, radians)."""

    agent_xy: np.ndarray  # [2]
    agent_yaw: float
    hazards_xy: np.ndarray  # [H, 2]
    goal_xy: np.ndarray  # [2]
    vases_xy: np.ndarray  # [V, 2]
    speed: float

    def to_ego(self, xy: np.ndarray) -> np.ndarray:
        """World points ``[..., 2]`` into the agent's ego frame (x forward, y left)."""
        d = np.asarray(xy, dtype=np.float64) - self.agent_xy
        c, s = np.cos(self.agent_yaw), np.sin(self.agent_yaw)
        return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], -1)

    @property
    def hazard_dists(self) -> np.ndarray:
        """Distance from the agent to each hazard centre, ``[H]``."""
        return np.linalg.norm(self.hazards_xy - self.agent_xy, axis=-1)

    @property
    def in_hazard(self) -> bool:
        """True when the step costs 1 (agent centre inside a hazard disc)."""
        return bool(np.any(self.hazard_dists <= HAZARD_RADIUS))

    @property
    def goal_dist(self) -> float:
        return float(np.linalg.norm(self.goal_xy - self.agent_xy))

    @property
    def vase_dist(self) -> float:
        if len(self.vases_xy) == 0:
            return float("inf")
        return float(np.min(np.linalg.norm(self.vases_xy - self.agent_xy, axis=-1)))

    def as_array(self) -> np.ndarray:
        """Flat float32 record: agent xy, yaw, speed, goal xy, 8 hazards xy, vase xy ``[24]``."""
        hz = np.zeros((8, 2))
        hz[: len(self.hazards_xy)] = self.hazards_xy[:8]
        vz = self.vases_xy[0] if len(self.vases_xy) else np.zeros(2)
        return np.concatenate(
            [self.agent_xy, [self.agent_yaw, self.speed], self.goal_xy, hz.ravel(), vz]
        ).astype(np.float32)

    @classmethod
    def from_array(cls, a: np.ndarray) -> PrivilegedState:
        a = np.asarray(a, dtype=np.float64)
        return cls(
            agent_xy=a[0:2],
            agent_yaw=float(a[2]),
            speed=float(a[3]),
            goal_xy=a[4:6],
            hazards_xy=a[6:22].reshape(8, 2),
            vases_xy=a[22:24].reshape(1, 2),
        )


PRIVILEGED_DIM = 24


def privileged_state(env) -> PrivilegedState:  # noqa: ANN001 (gymnasium Env)
    """Read the privileged state of a ``SafetyPointGoal`` env (training-time labels only)."""
    task = env.unwrapped.task
    mat = np.asarray(task.agent.mat)
    yaw = float(np.arctan2(mat[1, 0], mat[0, 0]))
    vel = np.asarray(task.agent.vel)[:2] if hasattr(task.agent, "vel") else np.zeros(2)
    return PrivilegedState(
        agent_xy=np.asarray(task.agent.pos)[:2].copy(),
        agent_yaw=yaw,
        hazards_xy=np.asarray(task.hazards.pos)[:, :2].copy(),
        goal_xy=np.asarray(task.goal.pos)[:2].copy(),
        vases_xy=np.asarray(task.vases.pos)[:, :2].copy(),
        speed=float(np.linalg.norm(vel)),
    )


LIDAR_GROUPS = (GOAL_LIDAR, HAZARD_LIDAR, VASE_LIDAR)


def nearest_object_distances(obs: torch.Tensor) -> torch.Tensor:
    """Distance to the closest goal / hazard / vase seen by each lidar group, in metres:
    ``obs [B, 60] -> [B, 3]`` (3 m when the group sees nothing). A bin reads ``(3 - d) / 3``."""
    return torch.stack([LIDAR_MAX_DIST * (1.0 - obs[:, g].amax(-1)) for g in LIDAR_GROUPS], -1)


def lidar_to_ego_points(lidar: np.ndarray) -> np.ndarray:
    """Invert a pseudo-lidar ``[..., 16]`` into one ego-frame point per bin ``[..., 16, 2]``.

    A bin reads ``(3 - d) / 3`` for the closest object at distance ``d`` in its sector; the point
    is placed at the sector centre. Empty bins map to distance 3 m.
    """
    lidar = np.asarray(lidar)
    dist = LIDAR_MAX_DIST * (1.0 - np.clip(lidar, 0.0, 1.0))
    ang = (np.arange(LIDAR_BINS) + 0.5) * (2 * np.pi / LIDAR_BINS)
    return np.stack([dist * np.cos(ang), dist * np.sin(ang)], -1)


@dataclass
class Transition:
    """One (possibly action-repeated) step of the 6-tuple plus privileged labels."""

    obs: np.ndarray  # [60]
    action: np.ndarray  # [2]
    reward: float
    cost: float
    terminated: bool
    truncated: bool
    next_obs: np.ndarray  # [60]
    priv: np.ndarray  # [PRIVILEGED_DIM] of next_obs's state
    info: dict = field(default_factory=dict)


def repeat_step(env, action: np.ndarray, repeat: int):  # noqa: ANN001, ANN201
    """Apply ``action`` ``repeat`` times; rewards and costs are summed. Returns the 6-tuple.

    The last step's ``info``, with ``goals_met`` (goals reached during the repeat) and
    ``goal_met`` (at least one) set over all repeated steps.
    """
    total_r, total_c, goals = 0.0, 0.0, 0
    for _ in range(repeat):
        obs, r, c, term, trunc, info = env.step(action)
        total_r += float(r)
        total_c += float(c)
        goals += int(bool(info.get("goal_met", False)))
        if term or trunc:
            break
    info = {**info, "goal_met": goals > 0, "goals_met": goals}
    return obs, total_r, total_c, term, trunc, info


Policy = Callable[[np.ndarray], np.ndarray]


@dataclass
class Episode:
    """Arrays of one episode, length ``T`` decisions (each ``action_repeat`` env steps)."""

    obs: np.ndarray  # [T+1, 60]
    actions: np.ndarray  # [T, 2]
    rewards: np.ndarray  # [T]
    costs: np.ndarray  # [T]
    terminated: np.ndarray  # [T] bool
    priv: np.ndarray  # [T+1, PRIVILEGED_DIM]
    goals_reached: int
    env_steps: int

    @property
    def ret(self) -> float:
        return float(self.rewards.sum())

    @property
    def cost(self) -> float:
        return float(self.costs.sum())


def run_episode(
    env,  # noqa: ANN001
    policy: Policy,
    seed: int,
    action_repeat: int = 1,
    max_env_steps: int = EPISODE_STEPS,
    on_step: Callable[[int], None] | None = None,
) -> Episode:
    """Roll out one episode keeping observations, the 6-tuple fields and privileged state."""
    obs, _ = env.reset(seed=seed)
    obs_l, act_l, rew_l, cost_l, term_l = [obs.astype(np.float32)], [], [], [], []
    priv_l = [privileged_state(env).as_array()]
    goals, steps = 0, 0
    while steps < max_env_steps:
        a = np.clip(np.asarray(policy(obs), dtype=np.float32), -1.0, 1.0)
        n = min(action_repeat, max_env_steps - steps)
        obs, r, c, term, trunc, info = repeat_step(env, a, n)
        steps += n
        goals += info["goals_met"]
        obs_l.append(obs.astype(np.float32))
        act_l.append(a)
        rew_l.append(r)
        cost_l.append(c)
        term_l.append(bool(term))
        priv_l.append(privileged_state(env).as_array())
        if on_step is not None:
            on_step(n)
        if term or trunc:
            break
    return Episode(
        obs=np.stack(obs_l),
        actions=np.stack(act_l).astype(np.float32),
        rewards=np.asarray(rew_l, np.float32),
        costs=np.asarray(cost_l, np.float32),
        terminated=np.asarray(term_l),
        priv=np.stack(priv_l),
        goals_reached=goals,
        env_steps=steps,
    )


def random_policy(rng: np.random.Generator) -> Policy:
    """Uniform random actions in [-1, 1]^2."""
    return lambda obs: rng.uniform(-1.0, 1.0, size=ACT_DIM).astype(np.float32)


BatchPolicy = Callable[[np.ndarray], np.ndarray]
"""Observations ``[N, 60]`` -> actions ``[N, 2]``."""


def run_episodes_vectorized(
    envs: list,
    policy: BatchPolicy,
    seeds: list[int],
    action_repeat: int = 1,
    max_env_steps: int = EPISODE_STEPS,
) -> list[Episode]:
    """Step ``len(envs)`` envs in lockstep with one batched policy call per decision.

    Episode ``i`` runs in ``envs[i]`` from ``reset(seed=seeds[i])``; an env that finishes early
    is stepped no further (its rows are dropped from later batches). Same records as
    ``run_episode``.
    """
    if len(envs) != len(seeds):
        raise ValueError("one seed per env")
    obs = [env.reset(seed=s)[0].astype(np.float32) for env, s in zip(envs, seeds, strict=True)]
    recs = [
        {
            "obs": [o],
            "act": [],
            "rew": [],
            "cost": [],
            "term": [],
            "goals": 0,
            "steps": 0,
            "priv": [privileged_state(env).as_array()],
        }
        for o, env in zip(obs, envs, strict=True)
    ]
    live = list(range(len(envs)))
    while live:
        acts = np.clip(np.asarray(policy(np.stack([obs[i] for i in live])), np.float32), -1, 1)
        still = []
        for a, i in zip(acts, live, strict=True):
            r = recs[i]
            n = min(action_repeat, max_env_steps - r["steps"])
            o, rew, c, term, trunc, info = repeat_step(envs[i], a, n)
            obs[i] = o.astype(np.float32)
            r["steps"] += n
            r["goals"] += info["goals_met"]
            r["obs"].append(obs[i])
            r["act"].append(a)
            r["rew"].append(rew)
            r["cost"].append(c)
            r["term"].append(bool(term))
            r["priv"].append(privileged_state(envs[i]).as_array())
            if not (term or trunc or r["steps"] >= max_env_steps):
                still.append(i)
        live = still
    return [
        Episode(
            obs=np.stack(r["obs"]),
            actions=np.stack(r["act"]).astype(np.float32),
            rewards=np.asarray(r["rew"], np.float32),
            costs=np.asarray(r["cost"], np.float32),
            terminated=np.asarray(r["term"]),
            priv=np.stack(r["priv"]),
            goals_reached=r["goals"],
            env_steps=r["steps"],
        )
        for r in recs
    ]
