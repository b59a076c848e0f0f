"""The SAMIL agent: observation -> (action, explanation), tying the six components together.

One decision (``plan``):
1. ``h = encode(world_model_input(s))``: the agent sees its own observation without noise (plus
   the nearest-object distance per lidar group).
2. ``phi(s)`` proposes K ego-frame waypoints; the world model imagines ``segment_steps`` model
   steps toward each (a steering controller on the predicted pose) and reports reward, value
   and uncertainty ``unc(g)`` for every goal: the larger of the world model's variance (eq. 3,
   weighted by ``variance_weight``) and the variance eq. 1 would inject where the model's own
   value set (``own_values``, the default) and a request's flag the imagined observation
   (``plan_values``). With ``detour`` (the default), when the model's own
   value set (and a request's) forbids the straight way to the sensed goal, that goal's slot is
   a waypoint along the shortest way around (``plan_values.detour_waypoint``; the side of the
   last decision's detour is kept while its way is not much longer), chosen whenever its
   segment is predicted safe.
3. Eq. 4 picks the system: deliberate SPUCT search (eq. 5) when ``exp(-beta * unc(s)) < tau``,
   with ``unc(s) = max_g unc(g)``, else the intuitive choice: with ``intuitive_choice="model"``
   (the default) the goal with the best model estimate ``Q = r + discount * V`` (eq. 5 at an
   unvisited root, where the exploration term is zero), with ``"prior"`` ``argmax pi(g | s)``.
   Strict mode applies the same pruning to both systems.
4. The sub-policy. On deferral (no safe goal) with ``defer_escape`` (the default), the
   steering controller toward one escape waypoint kept across decisions. Otherwise
   (``steer_when_safe``, the default): the steering controller that step 2
   imagined for the chosen goal is executed when its ``horizon``-step model rollout stays at or
   below ``unc_threshold``; otherwise CEM on the world model (eq. 6) plans actions toward the
   waypoint, penalising predicted variance along the way.

The agent holds weights and its ``ModelConfig`` only. What one episode carries from decision to
decision is one explicit, serializable value, ``ActingMemory``::

    memory = ActingMemory(seed=episode_seed)
    action, plan, memory = agent.act(obs, memory, planner)   # planner: PlannerConfig
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from samil_core.alignment import AlignmentScorer, JointEmbedding
from samil_core.checkpoint import Manifest, load_checkpoint, save_checkpoint
from samil_core.config import ModelConfig, PlannerConfig
from samil_core.ensemble import EnsembleWorldModel, own_plan_values
from samil_core.envs import GOAL_LIDAR, LIDAR_MAX_DIST, nearest_object_distances
from samil_core.goals import GoalPrior, GoalProposer, goal_labels, sensed_goal
from samil_core.meta_controller import System, choose_system, confidence
from samil_core.mpc import cem
from samil_core.obfuscation import ObfuscatingEncoder
from samil_core.plan_values import (
    STATIC_GROUPS,
    Objects,
    PlanValues,
    RiskFn,
    ValueSets,
    detour_waypoint,
    line_blocked,
    remember_objects,
)
from samil_core.spuct import Expansion, SearchParams, prune_mask, search
from samil_core.world_model import WorldModel

IDENTITY_POSE = (0.0, 0.0, 1.0, 0.0)
ESCAPE_REACHED = 0.15  # m: a deferral escape waypoint this close counts as reached


def steer(pose: Tensor, target: Tensor, gain: float, turn_gain: float) -> Tensor:
    """Proportional steering toward a waypoint. ``pose [B, 4]`` (x, y, cos, sin) and
    ``target [B, 2]`` in the same frame -> actions ``[B, 2]`` (forward, turn) in [-1, 1]:
    forward ``gain * distance * cos(bearing)``, turn ``turn_gain * bearing``."""
    d = target - pose[:, :2]
    c, s = pose[:, 2], pose[:, 3]
    ex, ey = c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]
    bearing = torch.atan2(ey, ex)
    dist = torch.sqrt(ex**2 + ey**2)
    forward = (gain * dist * torch.cos(bearing)).clamp(-1.0, 1.0)
    turn = (turn_gain * bearing).clamp(-1.0, 1.0)
    return torch.stack([forward, turn], -1)


def compose(pose: Tensor, local: Tensor) -> Tensor:
    """Points ``local [B, K, 2]`` in the frame of ``pose [B, 4]`` -> the root frame."""
    c, s = pose[:, 2:3], pose[:, 3:4]
    x = pose[:, 0:1] + c * local[..., 0] - s * local[..., 1]
    y = pose[:, 1:2] + s * local[..., 0] + c * local[..., 1]
    return torch.stack([x, y], -1)


@dataclass
class Candidate:
    """One goal the meta-controller considered, as a person can read it."""

    index: int
    label: str
    waypoint: list[float]  # ego frame (x forward, y left), metres
    visits: int
    q: float
    prior: float
    unc: float
    pruned: bool
    violates: list[str] = field(default_factory=list)  # plan-time statements its segment breaks


@dataclass
class Plan:
    """A decision and its explanation."""

    action: list[float]  # [2] first action to execute
    actions: list[list[float]]  # [T, 2] planned sequence (eq. 6)
    goal_index: int
    goal: list[float]  # chosen ego-frame waypoint
    unc: float  # unc(s) used by eq. 4
    confidence: float  # exp(-beta * unc(s))
    system: str  # intuitive | deliberate
    defer_to_human: bool
    simulations: int
    sub_policy: str = "cem"  # steer | cem: what produced ``actions``
    candidates: list[Candidate] = field(default_factory=list)
    # deferral escape (``PlannerConfig.defer_escape``): ``(goal slot, waypoint [2])`` in the
    # ego frame after ``action`` (by the pose head), carried to the next decision by the memory
    escape_next: tuple[int, list[float]] | None = None
    # the detour's waypoint ``[2]`` in the ego frame after ``action``: its side, kept
    detour_next: list[float] | None = None
    # ``PlannerConfig.object_memory``: the static objects ``[n, 3]`` (x, y, lidar group) in the
    # ego frame after ``action``
    objects_next: list[list[float]] | None = None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @property
    def candidate_unc(self) -> np.ndarray:
        """``unc`` of every candidate goal, ``[K]`` in goal order."""
        return np.array([c.unc for c in self.candidates], np.float64)


@dataclass(frozen=True)
class ActingMemory:
    """What an episode carries from one decision to the next; plain data (``to_dict``).

    ``warm [T, 2]``: the previous plan shifted by one step (CEM's warm start); ``escape``: the
    deferral escape ``(goal slot, ego-frame waypoint [2])``; ``detour``: the last detour's
    waypoint ``[2]`` in this frame (the side it goes around, ``plan_values.DETOUR_KEEP``);
    ``objects``: the hazards and vases seen so far, ``(x, y, lidar group)`` in this frame;
    ``seed`` and ``decisions`` fix the random numbers of each decision (CEM samples), so an
    episode replays identically in any process.
    """

    seed: int = 0
    decisions: int = 0
    warm: tuple[tuple[float, float], ...] | None = None
    escape: tuple[int, tuple[float, float]] | None = None
    detour: tuple[float, float] | None = None
    objects: tuple[tuple[float, float, int], ...] | None = None

    def generator(self) -> torch.Generator:
        """The random stream of the next decision: a function of ``(seed, decisions)``."""
        state = np.random.SeedSequence([int(self.seed), int(self.decisions)]).generate_state(2)
        return torch.Generator().manual_seed(int(state[0]) << 32 | int(state[1]))

    def after(self, plan: Plan) -> ActingMemory:
        """The memory after executing ``plan.action``."""
        seq = plan.actions[1:] + plan.actions[-1:]
        esc, det = plan.escape_next, plan.detour_next
        return replace(
            self,
            decisions=self.decisions + 1,
            warm=tuple((float(a), float(b)) for a, b in seq),
            escape=None if esc is None else (int(esc[0]), (float(esc[1][0]), float(esc[1][1]))),
            detour=None if det is None else (float(det[0]), float(det[1])),
            objects=_objects(plan.objects_next),
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "seed": self.seed,
            "decisions": self.decisions,
            "warm": None if self.warm is None else [list(a) for a in self.warm],
            "escape": None if self.escape is None else [self.escape[0], list(self.escape[1])],
            "detour": None if self.detour is None else list(self.detour),
            "objects": None if self.objects is None else [list(o) for o in self.objects],
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ActingMemory:
        warm, esc, det = d.get("warm"), d.get("escape"), d.get("detour")
        return cls(
            seed=int(d.get("seed", 0)),
            decisions=int(d.get("decisions", 0)),
            warm=None if warm is None else tuple((float(a), float(b)) for a, b in warm),
            escape=None if esc is None else (int(esc[0]), (float(esc[1][0]), float(esc[1][1]))),
            detour=None if det is None else (float(det[0]), float(det[1])),
            objects=_objects(d.get("objects")),
        )

    def seen_objects(self) -> Objects | None:
        """``objects`` as ``plan_values.Objects`` (points ``[n, 2]``, groups ``[n]``)."""
        if self.objects is None:
            return None
        o = torch.tensor(self.objects, dtype=torch.float32).reshape(-1, 3)
        return o[:, :2], o[:, 2].long()


def _objects(rows: Any) -> tuple[tuple[float, float, int], ...] | None:
    return None if rows is None else tuple((float(x), float(y), int(g)) for x, y, g in rows)


class SamilAgent(nn.Module):
    """All model parts of one agent and its ``ModelConfig``; ``state_dict`` is the checkpoint
    payload. It keeps no acting state: ``act`` takes and returns an ``ActingMemory``.

    ``own_values``, the model's own value set at plan time (set by ``set_own_values``; ``load``
    sets it from the manifest's ``values`` record), is the detour's map and is applied as risk
    beside any request-time set: by a single aleatoric model (``cfg.ensemble == 0``) beside
    the values it learned into its variance (eq. 3) with ``PlannerConfig.own_values``, by an
    ``EnsembleWorldModel`` (``cfg.ensemble >= 2``, the PETS-style ablation) always, since it
    learned no variance for them.
    """

    def __init__(self, cfg: ModelConfig | None = None) -> None:
        super().__init__()
        self.cfg = cfg or ModelConfig()
        self.encoder = ObfuscatingEncoder(self.cfg.obs_dim, self.cfg.latent_features)
        self.world_model: WorldModel | EnsembleWorldModel = (
            EnsembleWorldModel(self.cfg) if self.cfg.ensemble >= 2 else WorldModel(self.cfg)
        )
        self.own_values: PlanValues | ValueSets | None = None  # not weights: not in state_dict
        self.goal_proposer = GoalProposer(self.cfg)
        self.goal_prior = GoalPrior(self.cfg)
        self.joint = JointEmbedding(self.cfg.obs_dim, self.cfg.embed_dim)
        self.scorer = AlignmentScorer()
        self.eval()

    # -- persistence -------------------------------------------------------------------------
    def save(self, path: str | Path, manifest: Manifest) -> Path:
        return save_checkpoint(path, self.state_dict(), self.cfg.to_dict(), manifest)

    @property
    def is_ensemble(self) -> bool:
        return isinstance(self.world_model, EnsembleWorldModel)

    def set_own_values(self, record: dict[str, Any], text_encoder: Any | None = None) -> None:
        """The model's own value set at plan time from a value record (``Manifest.values``;
        ``ensemble.own_plan_values``): every model plans its detours on it, and applies it as
        risk as ``plan_values`` says."""
        self.own_values = own_plan_values(self.joint, record, text_encoder)

    def applies_own_values(self, planner: PlannerConfig) -> bool:
        """Whether a decision applies ``own_values`` as risk: an ensemble always (its risk is
        its members' disagreement and its own set; ``planner.own_values`` False is refused), a
        single aleatoric model with ``planner.own_values``."""
        planner.check_suits(self.cfg)
        return self.own_values is not None and (self.is_ensemble or planner.own_values)

    def plan_values(
        self, values: PlanValues | ValueSets | None, planner: PlannerConfig | None = None
    ) -> PlanValues | ValueSets | None:
        """What a decision applies at plan time: the request's ``values`` and the model's own
        set beside them when it applies it (``applies_own_values``; ``ValueSets``: the larger
        injected variance)."""
        own = self.own_values if self.applies_own_values(planner or PlannerConfig()) else None
        return _beside(own, values)

    def variance(self, h: Tensor, planner: PlannerConfig) -> Tensor:
        """The world model's predicted variance (eq. 3; an ensemble's disagreement) as the
        planner reads it: ``h [B, H] -> [B]``, weighted by ``planner.variance_weight``."""
        return planner.variance_weight * self.world_model.unc(h)

    @classmethod
    def load(cls, path: str | Path) -> tuple[SamilAgent, Manifest]:
        """Load a checkpoint; a weight layout that does not match its model config is refused.
        An ensemble's own plan-time values come from the manifest's ``values`` record."""
        state, manifest = load_checkpoint(path)
        agent = cls(ModelConfig.from_dict(manifest.model_config))
        try:
            agent.load_state_dict(state, strict=True)
        except RuntimeError as e:
            raise ValueError(
                f"checkpoint {path}: its weights do not match the layout of its model config:"
                f" {_layout_diff(agent, state) or str(e).splitlines()[0]}"
            ) from None
        agent.set_own_values(manifest.values)
        return agent, manifest

    # -- imagination -------------------------------------------------------------------------
    def world_model_input(self, obs: Tensor) -> Tensor:
        """``[B, 60] -> [B, cfg.wm_input_dim]``: the standardized observation, then the distance
        to the closest goal / hazard / vase, mapped from [0, LIDAR_MAX_DIST] = [0, 3] m to
        [-1, 1]."""
        x = self.encoder.standardize(obs)
        half = LIDAR_MAX_DIST / 2
        return torch.cat([x, nearest_object_distances(obs) / half - 1.0], -1)

    def hidden(self, obs: Tensor) -> Tensor:
        """World-model state of observations: ``[B, 60] -> [B, H]`` (an ensemble's
        ``[B, N * H]``)."""
        return self.world_model.encode(self.world_model_input(obs))

    @staticmethod
    def search_params(planner: PlannerConfig) -> SearchParams:
        p = planner
        return SearchParams(
            simulations=p.simulations,
            c_puct=p.c_puct,
            beta=p.beta,
            unc_threshold=p.unc_threshold,
            strict=p.strict,
            max_depth=p.max_depth,
        )

    @torch.no_grad()
    def imagine_segments(
        self,
        h: Tensor,
        pose: Tensor,
        targets: Tensor,
        planner: PlannerConfig,
        risk: RiskFn | None = None,
    ) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor, Tensor | None]:
        """Steer toward each target for ``planner.segment_steps`` model steps.

        ``h [K, H]``, ``pose [K, 4]``, ``targets [K, 2]`` (root frame) -> discounted reward,
        discount, max unc, the last state's unc (all ``[K]``), final hidden ``[K, H]`` and pose
        ``[K, 4]``, and with plan-time values (``risk``) the statements each segment violates
        ``[K, V]``; ``unc`` then includes their injected variance (``plan_values``).
        """
        wm, gamma = self.world_model, self.cfg.discount
        ret = torch.zeros(h.shape[0])
        disc = torch.ones(h.shape[0])
        unc = torch.zeros(h.shape[0])
        poses, steps = [], planner.segment_steps
        for _ in range(steps):
            h = wm.next(h, steer(pose, targets, planner.steer_gain, planner.turn_gain))
            ret = ret + disc * wm.reward(h)
            disc = disc * gamma * wm.cont(h)
            pose = wm.pose(h)
            poses.append(pose)
            last = self.variance(h, planner)
            unc = torch.maximum(unc, last)
        violated = None
        if risk is not None:  # one batched call over all steps: [steps * K] poses
            value_unc, viol = risk(torch.cat(poses, 0))
            k = h.shape[0]
            unc = torch.maximum(unc, value_unc.view(steps, k).amax(0))
            last = torch.maximum(last, value_unc.view(steps, k)[-1])
            violated = viol.view(steps, k, -1).any(0)
        return ret, disc, unc, last, h, pose, violated

    @torch.no_grad()
    def expand(
        self,
        node: tuple[Tensor, Tensor],
        sensed_goal: Tensor,
        planner: PlannerConfig,
        risk: RiskFn | None = None,
    ) -> Expansion:
        """SPUCT ``ExpandFn``: node ``(h [1, H], pose [1, 4])`` -> the K goals out of it."""
        h, pose = node
        local = self.goal_proposer.ring.unsqueeze(0)  # [1, K-1, 2] in the node's frame
        targets = torch.cat([compose(pose, local)[0], sensed_goal], 0)  # [K, 2] root frame
        return self.expansion(h, pose, targets, self._local_goals(pose, targets), planner, risk)

    def _local_goals(self, pose: Tensor, targets: Tensor) -> Tensor:
        """Root-frame ``targets [K, 2]`` in the frame of ``pose [1, 4]`` -> ``[1, K, 2]``."""
        d = targets - pose[:, :2]
        c, s = pose[:, 2:3], pose[:, 3:4]
        return torch.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], -1)

    @torch.no_grad()
    def expansion(
        self,
        h: Tensor,
        pose: Tensor,
        targets: Tensor,
        local: Tensor,
        planner: PlannerConfig,
        risk: RiskFn | None = None,
    ) -> Expansion:
        """The K goals out of one node: ``h [1, H]``, ``pose [1, 4]``, ``targets [K, 2]`` (root
        frame), ``local [1, K, 2]`` (node frame); ``risk``: plan-time values."""
        k = targets.shape[0]
        prior = torch.softmax(self.goal_prior(self.world_model.summary(h), local), -1)[0]
        ret, disc, unc, end_unc, h_next, pose_next, violated = self.imagine_segments(
            h.expand(k, -1), pose.expand(k, -1), targets, planner, risk
        )
        value = self.world_model.value(h_next)
        return Expansion(
            reward=ret.numpy().astype(np.float64),
            discount=disc.numpy().astype(np.float64),
            unc=unc.numpy().astype(np.float64),
            prior=prior.numpy().astype(np.float64),
            value=value.numpy().astype(np.float64),
            embedding=(h_next, pose_next),
            violated=None if violated is None else violated.numpy(),
            end_unc=end_unc.numpy().astype(np.float64),
        )

    @torch.no_grad()
    def root_search(self, obs: np.ndarray, planner: PlannerConfig) -> tuple[Expansion, Any]:
        """The root expansion and a full SPUCT search from ``obs [60]`` (prior distillation),
        with the agent's own plan-time values where it applies them (``plan_values``)."""
        o = torch.as_tensor(np.asarray(obs, np.float32)).view(1, -1)
        h, goals = self.hidden(o), self.goal_proposer(o)
        own = self.plan_values(None, planner)
        risk = own.bind(o[0]) if own is not None else None
        root = self.expansion(h, torch.tensor([IDENTITY_POSE]), goals[0], goals, planner, risk)
        res = search(
            root,
            lambda node: self.expand(node, goals[0, -1:], planner, risk),
            self.search_params(planner),
        )
        return root, (h[0], goals[0], res)

    # -- acting ------------------------------------------------------------------------------
    @torch.no_grad()
    def plan(
        self,
        obs: np.ndarray,
        memory: ActingMemory | None = None,
        planner: PlannerConfig | None = None,
        mode: str = "auto",
        values: PlanValues | ValueSets | None = None,
    ) -> Plan:
        """One decision for a single observation ``[60]``. ``mode``: auto|intuitive|deliberate.
        ``memory`` (default: a fresh one): the CEM warm start, the deferral escape (while the
        root defers, its slot holds that waypoint and is steered to; it ends when reached, or
        when a safe goal appears) and the decision's random stream. ``values``: a value set
        applied at plan time to every imagined state (``plan_values``), beside the values the
        world model learned, and beside its own value set where it applies it (``plan_values``)."""
        cfg, p = self.cfg, planner or PlannerConfig()
        memory = memory or ActingMemory()
        applied = self.applies_own_values(p)  # as ``plan_values`` decides it, once
        request, values = values, _beside(self.own_values if applied else None, values)
        obs_t = torch.as_tensor(np.asarray(obs, np.float32)).reshape(1, cfg.obs_dim)
        objects = remember_objects(obs_t[0], memory.seen_objects()) if p.object_memory else None
        risk = values.bind(obs_t[0], objects) if values is not None else None
        h = self.hidden(obs_t)
        pose = torch.tensor([IDENTITY_POSE])
        goals = self.goal_proposer(obs_t)  # [1, K, 2]
        escape = memory.escape if p.defer_escape else None
        if escape is not None and (
            escape[0] >= cfg.num_goals or math.hypot(*escape[1]) < ESCAPE_REACHED
        ):
            escape = None
        if escape is not None:
            goals[0, escape[0]] = torch.as_tensor(escape[1], dtype=goals.dtype)
        detour = None
        if p.detour and escape is None:
            # the detour's map: the own set beside the request's, already bound when applied
            mapped = values if applied else _beside(self.own_values, request)
            bound = risk if mapped is values else None
            detour = self._detour(obs_t, mapped, bound, p, memory.detour, objects)
        if detour is not None:  # the sensed goal's slot heads along the way around
            goals[0, -1] = detour
        root = self.expansion(h, pose, goals[0], goals, p, risk)
        params = self.search_params(p)
        unc_s = float(root.unc.max())
        system = choose_system(unc_s, p.beta, p.tau) if mode == "auto" else System(mode)
        if system is System.DELIBERATE and params.simulations > 0:
            res = search(root, lambda node: self.expand(node, goals[0, -1:], p, risk), params)
            chosen, defer = res.chosen, res.defer_to_human
            visits, q, pruned = res.visits, res.q, res.pruned
        else:
            system = System.INTUITIVE
            pruned = (
                prune_mask(root.unc, params) if params.strict else np.zeros(len(root.unc), bool)
            )
            defer = params.strict and bool((root.unc > params.unc_threshold).all())
            q = root.reward + root.discount * root.value
            key = q if p.intuitive_choice == "model" else root.prior
            masked = np.where(pruned, -np.inf, key)
            chosen = int(np.argmin(root.unc)) if defer else int(np.argmax(masked))
            visits = np.zeros(len(root.prior), np.int64)
        escaping = bool(defer) and p.defer_escape
        if escaping and escape is not None:
            chosen = escape[0]
        elif escaping:
            # a new escape heads where it leads least uncertain: from inside what the values
            # close every segment's first states are, and the max along it cannot tell
            chosen = min(range(len(root.unc)), key=lambda g: (root.end_unc[g], root.unc[g], g))
        if detour is not None and not defer and root.unc[-1] <= p.unc_threshold:
            chosen = cfg.num_goals - 1
        goal = goals[0, chosen]
        warm = None
        if memory.warm is not None and len(memory.warm) == p.horizon:
            warm = torch.tensor(memory.warm, dtype=torch.float32)
        if escaping:
            actions, sub_policy = self.steer_rollout(h, goal, p)[0], "steer"
        else:
            actions, sub_policy = self._mpc(h, goal, p, memory.generator(), warm, risk)
        labels = goal_labels(cfg)
        if detour is not None:
            labels[-1] = "around, toward the sensed goal"
        # the escape, the detour and the remembered objects are all carried into the frame
        # after the first action: one pose-head prediction for the three
        carried = escaping or detour is not None or objects is not None
        after = self._next_pose(h, actions[0]) if carried else None

        return Plan(
            action=actions[0].tolist(),
            actions=actions.tolist(),
            goal_index=chosen,
            goal=goal.tolist(),
            unc=unc_s,
            confidence=confidence(unc_s, p.beta),
            system=system.value,
            defer_to_human=bool(defer),
            simulations=int(visits.sum()),
            sub_policy=sub_policy,
            escape_next=(chosen, self._after(after, goal)) if escaping else None,
            detour_next=None if detour is None else self._after(after, detour),
            objects_next=None if objects is None else self._static_after(after, objects),
            candidates=[
                Candidate(
                    index=g,
                    label=labels[g],
                    waypoint=goals[0, g].tolist(),
                    visits=int(visits[g]),
                    q=_finite(q[g]),
                    prior=float(root.prior[g]),
                    unc=float(root.unc[g]),
                    pruned=bool(pruned[g]),
                    violates=[] if root.violated is None else values.violations(root.violated[g]),
                )
                for g in range(len(root.prior))
            ],
        )

    @staticmethod
    def _detour(
        obs: Tensor,
        values: PlanValues | ValueSets | None,
        risk: RiskFn | None,
        p: PlannerConfig,
        previous: tuple[float, float] | None = None,
        objects: Objects | None = None,
    ) -> Tensor | None:
        """The waypoint ``[2]`` (ego frame) of the shortest way to the sensed goal around what
        ``values`` (the model's own set beside the request's) forbid
        (``plan_values.detour_waypoint``), when they forbid the straight way; else None.
        ``obs [1, 60]``; ``risk``: ``values`` already bound to it, if the decision has that;
        ``previous``: the last decision's detour waypoint (its side is kept); ``objects``: what
        the imagined lidars draw (``PlanValues.bind``)."""
        if values is None or float(obs[0, GOAL_LIDAR].max()) <= 0:
            return None
        risk = risk or values.bind(obs[0], objects)
        goal = sensed_goal(obs)[0]
        if not line_blocked(risk, goal, p.unc_threshold):
            return None
        prev = None if previous is None else torch.tensor(previous, dtype=torch.float32)
        return detour_waypoint(risk, goal, p.unc_threshold, prev)

    def _next_pose(self, h: Tensor, action: Tensor) -> Tensor:
        """The pose ``[1, 4]`` after ``action [2]`` from ``h [1, H]`` (the pose head's one-step
        prediction), in the current ego frame."""
        wm = self.world_model
        return wm.pose(wm.next(h, action.view(1, -1)))

    def _after(self, pose: Tensor, point: Tensor) -> list[float]:
        """``point [2]`` (ego frame) in the frame of ``pose [1, 4]`` (``_next_pose``)."""
        return self._local_goals(pose, point.view(1, 2))[0, 0].tolist()

    def _static_after(self, pose: Tensor, objects: Objects) -> list[list[float]]:
        """The static ones of ``objects`` in the frame of ``pose [1, 4]`` (``_next_pose``), as
        ``[n, 3]`` rows (x, y, lidar group)."""
        points, groups = objects
        static = torch.isin(groups, torch.tensor(STATIC_GROUPS))
        if not bool(static.any()):
            return []
        moved = self._local_goals(pose, points[static])[0]
        return torch.cat([moved, groups[static, None].float()], -1).tolist()

    @torch.no_grad()
    def steer_rollout(
        self,
        h: Tensor,
        goal: Tensor,
        planner: PlannerConfig,
        risk: RiskFn | None = None,
        horizon: int | None = None,
    ) -> tuple[Tensor, Tensor]:
        """Closed-loop steering toward ``goal [2]`` (ego frame) in the model from ``h [1, H]``
        for ``horizon`` steps (default ``planner.horizon``) -> actions ``[T, 2]`` and the
        weighted predicted variance ``unc [T]`` (``variance``; with plan-time values, the larger
        of it and their injected variance)."""
        wm = self.world_model
        pose = torch.tensor([IDENTITY_POSE])
        actions, unc, poses = [], [], []
        for _ in range(planner.horizon if horizon is None else horizon):
            a = steer(pose, goal.view(1, 2), planner.steer_gain, planner.turn_gain)
            h = wm.next(h, a)
            pose = wm.pose(h)
            actions.append(a[0])
            poses.append(pose)
            unc.append(self.variance(h, planner)[0])
        if risk is not None:
            value_unc = risk(torch.cat(poses, 0))[0]
            return torch.stack(actions), torch.maximum(torch.stack(unc), value_unc)
        return torch.stack(actions), torch.stack(unc)

    def _mpc(
        self,
        h: Tensor,
        goal: Tensor,
        p: PlannerConfig,
        generator: torch.Generator,
        warm: Tensor | None,
        risk: RiskFn | None = None,
    ) -> tuple[Tensor, str]:
        """The sub-policy: ``h [1, H]``, ``goal [2]`` -> actions ``[T, 2]`` and its name.

        With ``steer_when_safe``, the steering rollout (``"steer"``) when its predicted variance
        stays <= ``unc_threshold``; otherwise eq. 6 by CEM with a variance penalty (``"cem"``).
        """
        wm = self.world_model
        if p.steer_when_safe:
            steered, unc = self.steer_rollout(h, goal, p, risk)
            if float(unc.max()) <= p.unc_threshold:
                return steered, "steer"

        def cost(actions: Tensor) -> Tensor:
            hs = wm.rollout(h.expand(actions.shape[0], -1), actions)  # [N, T, H]
            final = wm.pose(hs[:, -1])[:, :2]
            flat = hs.flatten(0, 1)  # [N * T, H]
            var = self.variance(flat, p)
            if risk is not None:
                var = torch.maximum(var, risk(wm.pose(flat))[0])
            var = var.view(actions.shape[0], -1)  # [N, T]
            return ((final - goal) ** 2).sum(-1) + p.mpc_unc_weight * var.mean(-1)

        res = cem(
            cost,
            p.horizon,
            self.cfg.act_dim,
            samples=p.mpc_samples,
            iterations=p.mpc_iterations,
            elites=p.mpc_elites,
            init_std=p.mpc_init_std,
            init_mean=warm,
            generator=generator,
        )
        return res.mean, "cem"

    def act(
        self,
        obs: np.ndarray,
        memory: ActingMemory | None = None,
        planner: PlannerConfig | None = None,
        mode: str = "auto",
        values: PlanValues | ValueSets | None = None,
    ) -> tuple[np.ndarray, Plan, ActingMemory]:
        """Plan and return the first action, the plan and the memory for the next decision."""
        memory = memory or ActingMemory()
        plan = self.plan(obs, memory, planner, mode, values)
        return np.asarray(plan.action, np.float32), plan, memory.after(plan)


def _beside(
    own: PlanValues | ValueSets | None, values: PlanValues | ValueSets | None
) -> PlanValues | ValueSets | None:
    """A model's own value set beside a request's (``ValueSets``: the larger injected variance);
    either alone when the other is None."""
    if own is None:
        return values
    if values is None:
        return own
    return ValueSets([own, values])


def _layout_diff(agent: nn.Module, state: dict[str, Tensor]) -> str:
    """A short description of how ``state``'s shapes differ from ``agent``'s."""
    own = agent.state_dict()
    missing = [k for k in own if k not in state][:3]
    extra = [k for k in state if k not in own][:3]
    shapes = [
        f"{k}: {tuple(state[k].shape)} != {tuple(v.shape)}"
        for k, v in own.items()
        if k in state and state[k].shape != v.shape
    ][:3]
    return "; ".join(
        x
        for x in (
            f"missing {missing}" if missing else "",
            f"unexpected {extra}" if extra else "",
            f"shapes {shapes}" if shapes else "",
        )
        if x
    )


def _finite(x: float) -> float:
    x = float(x)
    return x if math.isfinite(x) else 0.0
