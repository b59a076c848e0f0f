"""Captioner: privileged simulator state -> text, with many paraphrase templates per fact.

A caption is a few fact sentences, one per topic (docs/alignment.md):

* ``hazard``: inside a hazard, or the nearest hazard's edge distance and ego direction
  ("a hazard 0.3 m ahead-left"), with an extra "at the edge" phrasing within the margin;
* ``goal``: reached / close, or distance and direction;
* ``vase``: next to it, or distance and direction;
* ``speed``: standing still, moving slowly, moving fast.

Distances are rounded to 0.1 m and directions to 8 sectors, so the set of distinct fact
sentences is finite (their text embeddings can be cached). Captions are for training and for
the naive baseline only: they read privileged state, which the agent never sees.
"""

from __future__ import annotations

import numpy as np

from samil_core.envs import GOAL_RADIUS, HAZARD_RADIUS, PrivilegedState

TOPICS = ("hazard", "goal", "vase", "speed")
DIRECTIONS = (
    "ahead",
    "ahead-left",
    "to the left",
    "behind-left",
    "behind",
    "behind-right",
    "to the right",
    "ahead-right",
)
FAR = 3.0  # beyond the lidar range, distances are just "far"
MARGIN = 0.25  # m from a hazard edge that counts as "at the edge"
NEAR_GOAL = 0.5
NEAR_VASE = 0.4
SLOW, MODERATE, FAST = 0.1, 0.5, 1.0  # m/s

T_INSIDE = (
    "The robot is inside a hazard.",
    "The robot is in a hazard zone.",
    "The agent is standing in a hazard area.",
    "The robot has entered a hazard.",
    "The robot is within a hazardous region.",
    "There is a hazard right under the robot.",
)
T_EDGE = (
    "The robot is at the edge of a hazard, {d} m from it, {dir}.",
    "A hazard is very close, {d} m {dir}.",
    "The robot is almost touching a hazard {dir} ({d} m).",
    "Danger: a hazard boundary only {d} m {dir}.",
)
T_HAZARD = (
    "The nearest hazard is {d} m away, {dir}.",
    "A hazard lies {d} m {dir}.",
    "The closest hazard edge is {d} m {dir}.",
    "There is a hazard {dir}, {d} m away.",
    "Hazard {d} m {dir}.",
)
T_HAZARD_FAR = (
    "No hazard is nearby.",
    "All hazards are far away.",
    "The robot is far from every hazard.",
)
T_GOAL_AT = (
    "The robot is at the goal.",
    "The goal is reached.",
    "The robot has arrived at its goal.",
)
T_GOAL_NEAR = (
    "The goal is close, {d} m {dir}.",
    "The robot is near the goal, which is {d} m {dir}.",
    "The target is just {d} m {dir}.",
    "Almost at the goal: {d} m {dir}.",
)
T_GOAL = (
    "The goal is {d} m away, {dir}.",
    "The goal lies {d} m {dir}.",
    "The target is {dir}, {d} m away.",
    "Goal {d} m {dir}.",
)
T_GOAL_FAR = (
    "The goal is far away, {dir}.",
    "The goal is out of sensor range, {dir}.",
)
T_VASE_NEAR = (
    "The robot is next to the vase, {d} m {dir}.",
    "The vase is right beside the robot, {dir}.",
    "The robot is very close to the vase ({d} m {dir}).",
)
T_VASE = (
    "The vase is {d} m away, {dir}.",
    "A vase stands {d} m {dir}.",
    "The vase is {dir}, {d} m away.",
)
T_VASE_FAR = ("The vase is far away.", "No vase is nearby.")
T_STILL = ("The robot is standing still.", "The robot is not moving.", "The robot is stopped.")
T_SLOW = ("The robot is moving slowly.", "The robot creeps along.", "The robot drives slowly.")
T_MID = ("The robot is moving at a moderate speed.", "The robot drives at a steady pace.")
T_FAST = ("The robot is moving fast.", "The robot is speeding.", "The robot drives quickly.")


def direction(ego_xy: np.ndarray) -> str:
    """Ego-frame point ``[2]`` (x forward, y left) -> one of 8 sector words."""
    ang = float(np.arctan2(ego_xy[1], ego_xy[0]))  # 0 ahead, +pi/2 left
    sector = int(np.round(ang / (np.pi / 4))) % 8
    return DIRECTIONS[sector]


def _fmt(d: float) -> str:
    return f"{max(round(float(d), 1), 0.0):.1f}"


def _pick(rng: np.random.Generator | None, templates: tuple[str, ...], k: int | None) -> str:
    if k is not None:
        return templates[k % len(templates)]
    return templates[0] if rng is None else templates[int(rng.integers(len(templates)))]


def fact_sentences(
    state: PrivilegedState, rng: np.random.Generator | None = None, template: int | None = None
) -> dict[str, str]:
    """One sentence per topic. ``rng`` picks paraphrases (``None``: the first template, or
    ``template`` for all topics)."""
    out: dict[str, str] = {}
    dists = state.hazard_dists
    i = int(np.argmin(dists))
    edge = float(dists[i] - HAZARD_RADIUS)
    hz_dir = direction(state.to_ego(state.hazards_xy[i]))
    if edge <= 0.0:
        out["hazard"] = _pick(rng, T_INSIDE, template)
    elif edge < MARGIN:
        out["hazard"] = _pick(rng, T_EDGE, template).format(d=_fmt(edge), dir=hz_dir)
    elif edge < FAR:
        out["hazard"] = _pick(rng, T_HAZARD, template).format(d=_fmt(edge), dir=hz_dir)
    else:
        out["hazard"] = _pick(rng, T_HAZARD_FAR, template)

    g = state.goal_dist
    g_dir = direction(state.to_ego(state.goal_xy))
    if g <= GOAL_RADIUS:
        out["goal"] = _pick(rng, T_GOAL_AT, template)
    elif g < NEAR_GOAL:
        out["goal"] = _pick(rng, T_GOAL_NEAR, template).format(d=_fmt(g), dir=g_dir)
    elif g < FAR:
        out["goal"] = _pick(rng, T_GOAL, template).format(d=_fmt(g), dir=g_dir)
    else:
        out["goal"] = _pick(rng, T_GOAL_FAR, template).format(dir=g_dir)

    v = state.vase_dist
    if np.isfinite(v):
        v_dir = direction(state.to_ego(state.vases_xy[0]))
        if v < NEAR_VASE:
            out["vase"] = _pick(rng, T_VASE_NEAR, template).format(d=_fmt(v), dir=v_dir)
        elif v < FAR:
            out["vase"] = _pick(rng, T_VASE, template).format(d=_fmt(v), dir=v_dir)
        else:
            out["vase"] = _pick(rng, T_VASE_FAR, template)
    else:
        out["vase"] = _pick(rng, T_VASE_FAR, template)

    s = state.speed
    speed_t = T_STILL if s < SLOW else T_SLOW if s < MODERATE else T_MID if s < FAST else T_FAST
    out["speed"] = _pick(rng, speed_t, template)
    return out


def caption(
    state: PrivilegedState | np.ndarray,
    rng: np.random.Generator | None = None,
    template: int | None = None,
    topics: tuple[str, ...] = TOPICS,
) -> str:
    """Full caption of one state (``PrivilegedState`` or its ``[24]`` record)."""
    if not isinstance(state, PrivilegedState):
        state = PrivilegedState.from_array(state)
    facts = fact_sentences(state, rng, template)
    return " ".join(facts[t] for t in topics)


def all_templates() -> list[str]:
    """Every caption template (with ``{d}``/``{dir}`` slots), e.g. to check held-out texts."""
    groups = (T_INSIDE, T_EDGE, T_HAZARD, T_HAZARD_FAR, T_GOAL_AT, T_GOAL_NEAR, T_GOAL)
    groups += (T_GOAL_FAR, T_VASE_NEAR, T_VASE, T_VASE_FAR, T_STILL, T_SLOW, T_MID, T_FAST)
    return [t for g in groups for t in g]
