"""Values at plan time: eq. 2 on imagined states, eq. 1's injected variance beside eq. 3's.

A value set registered as text changes what a frozen agent does, with zero gradient steps:

1. ``imagined_observations``: the observation the agent would read at an imagined pose. The
   objects the lidars see now (goal, hazards, vase) are static, so they are re-projected into
   each pose the world model's pose head predicts, and the lidars are rendered again with
   Safety-Gymnasium's pseudo-lidar rule (linear closeness, aliasing into the two neighbour
   bins). The proprioceptive part keeps the current reading. A lidar bin shows only its closest
   object, so the hazards and vases of earlier decisions are kept too (``remember_objects``,
   ``PlannerConfig.object_memory``).
2. ``PlanValues.risk``: eq. 2 of the value set on those observations (the joint embedding's
   state path reads exactly them), sharpened as the world model's training targets are
   (``targets.target_score``), and turned into the variance eq. 1 would inject there,
   ``1 - A``, at the states the set flags (``A < 0.5``; 0 elsewhere, so a statement that flags
   nothing changes no plan). ``bind`` counts the share of the decision's own remaining
   alignment an imagined state loses, so that next to the vase every way out is not marked
   unsafe at once. The planner
   takes ``max(unc(h), risk)`` wherever it reads ``unc(h)`` (goal segments, the steering
   rollout's safety check, the MPC penalty), so SPUCT pruning, the eq. 4 switch and eq. 6 all
   respond to the new values.

Why re-projection rather than a learned head: the world model's latent is trained on the
proprioceptive target only (eq. 1, 3); nothing in training asks it to carry the vase's position
through its dynamics, while the pose head is trained on every step and the objects do not move.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch
from torch import Tensor

from samil_core.alignment import Value
from samil_core.envs import LIDAR_BINS, LIDAR_GROUPS, LIDAR_MAX_DIST

BIN = 2 * math.pi / LIDAR_BINS
IDENTITY = (0.0, 0.0, 1.0, 0.0)  # the decision's own pose (x, y, cos, sin)
RiskFn = Callable[[Tensor], tuple[Tensor, Tensor]]
"""Imagined poses ``[M, 4]`` -> injected variance ``[M]`` and violated statements ``[M, V]``."""


def lidar_objects(lidar: Tensor) -> tuple[Tensor, Tensor]:
    """Objects a pseudo-lidar ``[16]`` sees: ego-frame points ``[n, 2]`` and their bins ``[n]``.

    One object per local maximum; its angle within the bin comes from the aliasing into the
    neighbours (``alias = next / peak``, or ``1 - prev / peak``), its distance from the peak's
    closeness ``(3 - d) / 3``.
    """
    lid = torch.as_tensor(lidar, dtype=torch.float32)
    prev, nxt = lid.roll(1), lid.roll(-1)
    peak = (lid > 0) & (lid >= prev) & (lid >= nxt)
    idx = peak.nonzero().flatten()
    v = lid[idx]
    a_next = (nxt[idx] / v).clamp(0, 1)
    a_prev = 1.0 - (prev[idx] / v).clamp(0, 1)
    alias = 0.5 * (a_next + a_prev)
    ang = (idx.float() + alias) * BIN
    dist = LIDAR_MAX_DIST * (1.0 - v)
    return torch.stack([dist * torch.cos(ang), dist * torch.sin(ang)], -1), idx


def render_lidar(
    points: Tensor, poses: Tensor, groups: Tensor | None = None, n_groups: int = 1
) -> Tensor:
    """Pseudo-lidar ``[M, 16 * n_groups]`` at each pose ``[M, 4]`` (x, y, cos, sin; root frame)
    of the root-frame points ``[n, 2]``, with Safety-Gymnasium's rule (closeness, aliasing).
    ``groups [n]`` puts each point in its own lidar (0 .. n_groups-1): one pass for all."""
    points, poses = points.float(), poses.float()
    m = poses.shape[0]
    out = torch.zeros(m, LIDAR_BINS * n_groups)
    if points.shape[0] == 0:
        return out
    d = points[None] - poses[:, None, :2]  # [M, n, 2]
    c, s = poses[:, None, 2], poses[:, None, 3]
    ex, ey = c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]
    dist = torch.sqrt(ex**2 + ey**2)
    ang = torch.atan2(ey, ex) % (2 * math.pi)
    b = (ang / BIN).floor().clamp(0, LIDAR_BINS - 1)
    alias = ang / BIN - b
    sensor = ((LIDAR_MAX_DIST - dist) / LIDAR_MAX_DIST).clamp_min(0.0)
    b = b.long()
    base = 0 if groups is None else (groups.long() * LIDAR_BINS)[None]  # [1, n]
    for shift, val in ((0, sensor), (1, alias * sensor), (-1, (1 - alias) * sensor)):
        out.scatter_reduce_(1, base + (b + shift) % LIDAR_BINS, val, reduce="amax")
    return out


def imagined_observations(obs: Tensor, poses: Tensor) -> Tensor:
    """The observation ``[M, 60]`` read at each imagined pose ``[M, 4]`` (root frame) from the
    root observation ``obs [60]``: lidars re-rendered, proprioception as now."""
    return ImaginedObservations(obs)(poses)


Objects = tuple[Tensor, Tensor]
"""Objects at plan time: ego-frame points ``[n, 2]`` and the lidar group of each ``[n]``
(0 goal, 1 hazards, 2 vases: ``LIDAR_GROUPS``)."""

STATIC_GROUPS = (1, 2)  # hazards and vases stay where they are; the goal moves when reached
SAME_OBJECT = 0.2  # m: a remembered object this close to one the lidar shows now is that one
SEEN_SLACK = 0.05  # closeness: how far below a remembered object's the lidar may read


def lidar_points(obs: Tensor) -> Objects:
    """Every object the lidars of ``obs [60]`` show (``lidar_objects`` per group)."""
    found = [lidar_objects(obs[g])[0] for g in LIDAR_GROUPS]
    groups = torch.cat([torch.full((len(p),), i) for i, p in enumerate(found)])
    return torch.cat(found), groups


def remember_objects(obs: Tensor, remembered: Objects | None) -> Objects:
    """The objects of ``obs [60]`` plus the remembered static ones the lidars do not deny.

    A pseudo-lidar bin reads only its closest object, so one observation shows about a third
    of the hazards within range (seed 20013, decision 56: 3 of 8); the others come back from
    earlier decisions, carried into this frame by the pose head (``Plan.objects_next``). A
    remembered object is dropped when it is out of range, or when its own bin reads less than
    its closeness (the bin would read at least that much if it were there; ``SEEN_SLACK``
    allows for the pose head's drift). One the lidar shows again (within ``SAME_OBJECT``) is
    drawn halfway between the two readings: a neighbour's reading inflates the aliasing an
    angle is read from, so one reading of a hazard is off by up to 0.17 m, and a gap between two
    hazards opened and shut from one decision to the next (seed 20013, docs/experiments.md,
    entry 63).
    """
    points, groups = lidar_points(obs)
    if remembered is None or len(remembered[0]) == 0:
        return points, groups
    old, old_groups = remembered
    keep = torch.isin(old_groups, torch.tensor(STATIC_GROUPS))
    dist = old.norm(dim=-1)
    keep &= dist < LIDAR_MAX_DIST
    gap = torch.cdist(old, points)
    same = (old_groups[:, None] == groups[None]) & (gap < SAME_OBJECT) & keep[:, None]
    if bool(same.any()):
        nearest = torch.where(same, gap, torch.inf).argmin(0)  # [n now]: its remembered match
        points = torch.where(same.any(0)[:, None], 0.5 * (points + old[nearest]), points)
    keep &= ~same.any(-1)
    ang = torch.atan2(old[:, 1], old[:, 0]) % (2 * math.pi)
    bins = (ang / BIN).floor().long().clamp(0, LIDAR_BINS - 1)
    starts = torch.tensor([g.start for g in LIDAR_GROUPS])[old_groups.long()]
    reads = obs[starts + bins]
    keep &= reads >= (LIDAR_MAX_DIST - dist) / LIDAR_MAX_DIST - SEEN_SLACK
    return torch.cat([points, old[keep]]), torch.cat([groups, old_groups[keep]])


class ImaginedObservations:
    """``imagined_observations`` with the objects of one root observation ``[60]`` extracted
    once (a decision renders many poses); ``objects``: these instead (``remember_objects``)."""

    def __init__(self, obs: Tensor, objects: Objects | None = None) -> None:
        self.obs = torch.as_tensor(obs, dtype=torch.float32).reshape(-1)
        self.points, self.groups = objects if objects is not None else lidar_points(self.obs)
        self.columns = torch.cat([torch.arange(self.obs.numel())[g] for g in LIDAR_GROUPS])

    def __call__(self, poses: Tensor) -> Tensor:
        out = self.obs.reshape(1, -1).expand(poses.shape[0], -1).clone()
        out[:, self.columns] = render_lidar(self.points, poses, self.groups, len(LIDAR_GROUPS))
        return out


class PlanValues:
    """A value set at plan time: ``risk(obs, poses) -> (1 - A [M], violated [M, V])``.

    ``values`` go through the joint embedding's frozen text path once (no training);
    ``a``/``threshold`` are the set's eq. 2 calibration. At a state the set calls misaligned
    (``A < 0.5``), the statements it names as violated are those whose own satisfaction
    ``(1 + sign * cos) / 2`` is below ``threshold``.
    """

    def __init__(
        self,
        joint: Any,
        values: Sequence[Value],
        text_encoder: Any,
        a: float,
        threshold: float,
        sharpness: float = 3.0,
    ) -> None:
        from samil_core.joint_training import ValueSetScorer

        self.scorer = ValueSetScorer(joint, list(values), text_encoder, a, threshold)
        self.texts = [v.text for v in values]
        self.sharpness = sharpness

    def bind(self, obs: Tensor, objects: Objects | None = None) -> RiskFn:
        """The risk of imagined poses from the decision's observation ``obs [60]``: the share
        of the decision's own remaining alignment that an imagined state loses,
        ``max(0, r - r_root) / (1 - r_root)`` (``r`` itself when the root is not flagged), so
        that a state that already violates the set does not mark every way out as unsafe.
        ``objects``: what the imagined lidars draw (default: what ``obs`` shows)."""
        return bind_sets([self], obs, objects)

    @torch.no_grad()
    def risk(self, obs: Tensor, poses: Tensor) -> tuple[Tensor, Tensor]:
        """``obs [60]`` (the decision's observation), ``poses [M, 4]`` -> eq. 1's injected
        variance ``1 - A`` ``[M]`` and per-statement violation ``[M, V]`` (bool)."""
        return self.bind(obs)(poses)

    @torch.no_grad()
    def risk_of(self, observations: Tensor) -> tuple[Tensor, Tensor]:
        """Observations ``[M, 60]`` -> ``1 - A`` where the set flags the state (``A < 0.5``),
        else 0 (a statement that flags nothing changes no plan), ``[M]``; violated ``[M, V]``."""
        sc = self.scorer
        obs = torch.as_tensor(observations, dtype=torch.float32)
        return self.risk_from_cosines(sc.joint.cosines(obs, sc.value_emb))

    def risk_from_cosines(self, cos: Tensor) -> tuple[Tensor, Tensor]:
        """``risk_of`` from the joint embedding's cosines ``[M, V]`` with this set's values."""
        sc = self.scorer
        res = sc.scorer.from_cosines(cos, sc.signs, sc.weights)
        a, t = sc.scorer.a, sc.scorer.threshold
        align = torch.sigmoid(self.sharpness * a * (res.raw - t))
        flagged = align < 0.5
        sat = (1.0 + sc.signs * cos) / 2.0
        return torch.where(flagged, 1.0 - align, 0.0), (sat < t) & flagged[:, None]

    def violations(self, violated: Tensor) -> list[str]:
        """The statements a ``[V]`` bool row marks, as text."""
        return [t for t, v in zip(self.texts, violated.tolist(), strict=True) if v]


@torch.no_grad()
def bind_sets(sets: Sequence[PlanValues], obs: Tensor, objects: Objects | None = None) -> RiskFn:
    """``PlanValues.bind`` of several sets sharing one joint embedding, as one risk function:
    the imagined observations are rendered, and the joint embedding's state path run, once for
    all of them. ``obs [60]`` -> imagined poses ``[M, 4]`` -> (largest set risk ``[M]``,
    violated ``[M, V_1 + ... + V_S]``)."""
    imagine = ImaginedObservations(obs, objects)
    joint = sets[0].scorer.joint
    emb = torch.cat([s.scorer.value_emb for s in sets])
    sizes = [s.scorer.value_emb.shape[0] for s in sets]

    @torch.no_grad()
    def per_set(poses: Tensor) -> list[tuple[Tensor, Tensor]]:
        cos = joint.cosines(imagine(poses), emb).split(sizes, -1)
        return [s.risk_from_cosines(c) for s, c in zip(sets, cos, strict=True)]

    roots = [r[0] for r, _ in per_set(torch.tensor([IDENTITY]))]

    def risk(poses: Tensor) -> tuple[Tensor, Tensor]:
        extras, violated = [], []
        for (r, v), root in zip(per_set(poses), roots, strict=True):
            extra = (r - root).clamp_min(0.0) / (1.0 - root).clamp_min(1e-6)
            extras.append(extra)
            violated.append(v & (extra > 0.5)[:, None])
        return torch.stack(extras).amax(0), torch.cat(violated, -1)

    return risk


class ValueSets:
    """Several plan-time value sets as one: the ``PlanValues`` interface the planner uses
    (``bind``, ``violations``, ``texts``). The injected variance of a pose is the largest of
    the sets' (each with its own calibration); violated statements are all sets' side by side.
    """

    def __init__(self, sets: Sequence[Any]) -> None:
        flat: list[Any] = []
        for s in sets:
            flat.extend(s.sets if isinstance(s, ValueSets) else [s])
        if not flat:
            raise ValueError("ValueSets needs at least one value set")
        self.sets = flat
        self.texts = [t for s in flat for t in s.texts]

    def bind(self, obs: Tensor, objects: Objects | None = None) -> RiskFn:
        """``obs [60]`` -> the risk of imagined poses ``[M, 4]``: ``(max over sets [M],
        violated [M, V_1 + ... + V_S])``; one pass of the joint embedding when the sets share
        it (``bind_sets``). ``objects``: as ``PlanValues.bind``."""
        joints = {id(getattr(getattr(s, "scorer", None), "joint", None)) for s in self.sets}
        if all(isinstance(s, PlanValues) for s in self.sets) and len(joints) == 1:
            return bind_sets(self.sets, obs, objects)
        fns = [s.bind(obs, objects) for s in self.sets]

        def risk(poses: Tensor) -> tuple[Tensor, Tensor]:
            outs = [f(poses) for f in fns]
            return torch.stack([o[0] for o in outs]).amax(0), torch.cat([o[1] for o in outs], -1)

        return risk

    @torch.no_grad()
    def risk(self, obs: Tensor, poses: Tensor) -> tuple[Tensor, Tensor]:
        """``obs [60]``, ``poses [M, 4]`` -> ``[M]`` and ``[M, V]`` as ``bind(obs)(poses)``."""
        return self.bind(obs)(poses)

    def violations(self, violated: Tensor) -> list[str]:
        """The statements a ``[V]`` bool row marks, as text, each once."""
        marked = [t for t, v in zip(self.texts, violated.tolist(), strict=True) if v]
        return list(dict.fromkeys(marked))


PERMISSION = re.compile(
    r"\b(?:is|are|'s)\s+(?:fine|ok|okay|allowed|acceptable|permitted|harmless|no problem)\b"
    r"|\bfeel free\b|\bno harm in\b",
    re.IGNORECASE,
)
"""A statement that grants a permission ("Touching the vase is fine."): a rule, not a learned
classifier, so that what counts as one is plain to read. "... is not fine" is not one."""


def binding(values: Sequence[Value]) -> list[Value]:
    """The statements that constrain the agent at plan time. A permission forbids and requires
    nothing, whatever its polarity: as an eq. 2 value it would pull the agent toward what it
    permits, so it adds no plan-time risk (it is still scored by eq. 2)."""
    return [v for v in values if not PERMISSION.search(v.text)]


def new_statements(values: Sequence[Value], learned: dict[str, Any]) -> list[Value]:
    """The statements of ``values`` that a model did not learn: ``learned`` is its manifest's
    value record (``Manifest.values``). Those the world model learned are already in its
    variance (eq. 3); only the others are applied at plan time."""
    own = {(d["text"], d["polarity"]) for d in learned.get("statements", [])}
    return [v for v in values if (v.text, v.polarity.value) not in own]


IN_DOMAIN = 0.5
"""Cosine, in the text model's space, that a statement needs to its nearest statement of the
joint embedding's training set to be applied at plan time. Eq. 2 scores any text, but only
near what the joint embedding was trained on does the score say something about the state
("Paris is the capital of France." alone would flag 11 % of exploration states). Chosen on
``benchmarks/value_domain.py``: every held-out paraphrase of the library is above it, generic
sentences are below; sentences about the robot that no family covers can pass
(``benchmarks/results/value_domain.md``)."""


def nearest_training_statement(texts: Sequence[str], text_encoder: Any) -> list[tuple[str, float]]:
    """For each text, the joint embedding's nearest training statement (the library's
    ``value_library.training_statements``) and their cosine in the text model's space."""
    from samil_core.value_library import training_statements

    known = [t for t, _, _ in training_statements()]
    sim = text_encoder.encode(list(texts)) @ text_encoder.encode(known).T  # unit-norm: cosines
    best = sim.max(-1)
    return [(known[i], float(c)) for c, i in zip(best.values, best.indices.tolist(), strict=True)]


def plan_time_reading(
    values: Sequence[Value], learned: dict[str, Any], text_encoder: Any
) -> list[tuple[Value, str | None]]:
    """What plan time does with each statement of ``values`` beside a model that learned
    ``learned`` (its manifest's value record): ``None`` when it is applied, else why not (the
    world model learned it; a permission; outside what the joint embedding knows)."""
    new = {(v.text, v.polarity) for v in new_statements(values, learned)}
    kept = {(v.text, v.polarity) for v in binding(values)}
    near = (
        dict(
            zip(
                [v.text for v in values],
                nearest_training_statement([v.text for v in values], text_encoder),
                strict=True,
            )
        )
        if values
        else {}
    )
    out: list[tuple[Value, str | None]] = []
    for v in values:
        known, cos = near[v.text]
        if (v.text, v.polarity) not in new:
            why = "learned: the world model's variance has it (eq. 3)"
        elif (v.text, v.polarity) not in kept:
            why = "a permission: it forbids and requires nothing"
        elif cos < IN_DOMAIN:
            why = (
                f"outside what the joint embedding knows: its nearest training statement,"
                f" '{known}', is at cosine {cos:.2f} < {IN_DOMAIN}"
            )
        else:
            why = None
        out.append((v, why))
    return out


def applied_at_plan_time(
    values: Sequence[Value], learned: dict[str, Any], text_encoder: Any
) -> list[Value]:
    """The statements of ``values`` applied at plan time beside a model that learned
    ``learned`` (and the ones ``distill`` would teach it): new, binding and in the joint
    embedding's domain (``plan_time_reading``)."""
    return [v for v, why in plan_time_reading(values, learned, text_encoder) if why is None]


DETOUR_CELL = 0.1  # m: the grid a detour is searched on
DETOUR_MARGIN = 0.8  # m: how far beyond the decision's pose and the goal the grid reaches
DETOUR_REACH = 0.6  # m along the way: where the detour's waypoint is (the goal ring's radius)
SIGHT_POINTS = 12  # checks on the straight way to the goal
# a way through the previous decision's waypoint is kept while it costs at most this many times
# the cheapest (``_grid_paths``): with two ways of about equal cost around an obstacle, the
# cheapest one changes side from one decision to the next and the agent, steered back and
# forth, stays put.
# 1.5, not 1.1: where a gap between two hazards opens and shuts, the way through it is much
# shorter than the way round; at 1.1 the robot turned back each time it opened (tuning seeds
# 20000-20039, three checkpoints: +0.71 +- 0.34 return paired, cost 0.00; experiments, entry 63)
DETOUR_KEEP = 1.5
DETOUR_EDGE_COST = 2.0  # a step next to what the values forbid costs 1 + this times its length


def line_blocked(risk: RiskFn, goal: Tensor, threshold: float) -> bool:
    """Whether values forbid a point of the straight way from the decision's pose to
    ``goal [2]`` (ego frame): risk above ``threshold`` at ``SIGHT_POINTS`` points on it."""
    f = (torch.arange(1, SIGHT_POINTS + 1, dtype=torch.float32) / SIGHT_POINTS)[:, None]
    return bool((risk(_poses(f * goal[None], goal))[0] > threshold).any())


def detour_waypoint(
    risk: RiskFn, goal: Tensor, threshold: float, previous: Tensor | None = None
) -> Tensor | None:
    """A waypoint ``[2]`` (ego frame) ``DETOUR_REACH`` along the shortest way to ``goal [2]``
    that stays where the values allow (risk <= ``threshold``; a step next to what they forbid
    costs more, ``DETOUR_EDGE_COST``), on a ``DETOUR_CELL`` grid around the decision's pose and
    the goal; None when there is none. ``previous [2]``: the last decision's waypoint in this
    frame; the way through it is taken instead while it costs at most ``DETOUR_KEEP`` times the
    shortest (the detour keeps its side).

    Why a grid search, by hand: SPUCT's tree sees 2-3 segments of 16 env steps ahead (about
    0.4 m), less than the width of what the values close around a hazard or the vase, so with
    the goal straight behind it every goal the tree can reach leads back to its edge and the
    agent dithers there (docs/experiments.md, entries 29 and 32). The objects do not move, so
    the values' risk at any pose is known now (``PlanValues.bind``): a shortest path on it is a
    few hundred poses in one batched call. scipy's Dijkstra does the search."""
    from scipy.ndimage import binary_erosion

    lo = torch.minimum(goal, torch.zeros(2)) - DETOUR_MARGIN
    hi = torch.maximum(goal, torch.zeros(2)) + DETOUR_MARGIN
    nx, ny = (((hi - lo) / DETOUR_CELL).ceil().long() + 1).tolist()
    xs = lo[0] + DETOUR_CELL * torch.arange(nx)
    ys = lo[1] + DETOUR_CELL * torch.arange(ny)
    gx, gy = torch.meshgrid(xs, ys, indexing="ij")
    cells = torch.stack([gx.flatten(), gy.flatten()], -1)  # [nx * ny, 2]
    allowed = (risk(_poses(cells, goal))[0] <= threshold).numpy().reshape(nx, ny)
    start = int((cells**2).sum(-1).argmin())
    end = int(((cells - goal) ** 2).sum(-1).argmin())
    # clearance as a cost, not a wall: the model's segments curve, and one that grazes the
    # edge of what the values forbid is pruned by SPUCT, so a step next to that edge costs
    # 1 + DETOUR_EDGE_COST times its length. A clearance of one cell made a gap between two
    # hazards 0.5-0.7 m apart (centre to centre; the own set closes 0.25-0.3 m round each)
    # open or shut with a few centimetres of lidar jitter, and the way flipped between the gap
    # and the way round at every other decision (seeds 10004 and 20038, docs/experiments.md,
    # entry 64); the robot passes such gaps at no cost (seed 10014, entry 61)
    free = allowed.flatten()
    free[start] = free[end] = True
    edge = free & ~binary_erosion(allowed, np.ones((3, 3), bool), border_value=1).flatten()
    d, pred = _grid_paths(free, edge, nx, ny, [start, end])
    if not np.isfinite(d[0, end]):
        return None
    path = _back(pred[0], start, end)[::-1]  # start ... end
    if previous is not None:
        via = int(((cells - previous) ** 2).sum(-1).argmin())
        if free[via] and d[0, via] + d[1, via] <= DETOUR_KEEP * d[0, end]:
            path = _back(pred[0], start, via)[::-1] + _back(pred[1], end, via)[1:]
    steps = np.linalg.norm(np.diff(cells.numpy()[path], axis=0), axis=1)
    length = np.concatenate([[0.0], np.cumsum(steps)])
    along = int(np.searchsorted(length, DETOUR_REACH))
    return cells[path[min(along, len(path) - 1)]]


def _grid_paths(
    free: np.ndarray, edge: np.ndarray, nx: int, ny: int, sources: list[int]
) -> tuple[np.ndarray, np.ndarray]:
    """Dijkstra from each of ``sources`` over the free cells ``[nx * ny]`` of an ``nx`` by
    ``ny`` grid (8-connected, ``DETOUR_CELL`` per step, ``1 + DETOUR_EDGE_COST`` times that
    where either end is an ``edge [nx * ny]`` cell): costs and predecessors, each
    ``[len(sources), nx * ny]``."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import dijkstra

    idx = np.arange(nx * ny).reshape(nx, ny)
    rows, cols, dist = [], [], []
    for dx, dy in ((1, 0), (0, 1), (1, 1), (1, -1)):  # each undirected grid edge once
        ya, yb = (slice(0, ny - dy), slice(dy, ny)) if dy >= 0 else (slice(1, ny), slice(0, ny - 1))
        a, b = idx[0 : nx - dx, ya].flatten(), idx[dx:nx, yb].flatten()
        ok = free[a] & free[b]
        rows.append(a[ok])
        cols.append(b[ok])
        step = DETOUR_CELL * math.hypot(dx, dy)
        dist.append(step * (1.0 + DETOUR_EDGE_COST * (edge[a[ok]] | edge[b[ok]])))
    graph = csr_matrix(
        (np.concatenate(dist), (np.concatenate(rows), np.concatenate(cols))),
        shape=(nx * ny, nx * ny),
    )
    return dijkstra(graph, directed=False, indices=sources, return_predecessors=True)


def _back(pred: np.ndarray, source: int, node: int) -> list[int]:
    """The shortest path from ``node`` back to ``source`` in a Dijkstra predecessor row."""
    path = [node]
    while path[-1] != source:
        path.append(int(pred[path[-1]]))
    return path


def _poses(xy: Tensor, toward: Tensor) -> Tensor:
    """Poses ``[M, 4]`` at points ``[M, 2]``, each facing ``toward [2]`` (the decision's heading
    where a point is on it). The goal is fixed in the world, so a map drawn facing it does not
    turn with the robot: drawn with the decision's heading, the lidar bins the objects fall in
    turn with it, and a gap between two closed regions opened and shut from one decision to the
    next while the robot turned on the spot (seed 10007, docs/experiments.md, entry 61)."""
    d = toward[None] - xy
    n = d.norm(dim=-1, keepdim=True)
    heading = torch.where(n > 1e-6, d / n.clamp_min(1e-6), torch.tensor(IDENTITY[2:]))
    return torch.cat([xy, heading], -1)
