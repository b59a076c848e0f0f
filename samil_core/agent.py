"""The SAMIL agent: observation -> (action, explanation), tying the six components together.

One decision (``plan``):
1. ``h = encode(world_model_input(s))``: the agent sees its own observation without noise (plus
   the nearest-object distance per lidar group).
2. ``phi(s)`` proposes K ego-frame waypoints; the world model imagines ``segment_steps`` model
   steps toward each (a steering controller on the predicted pose) and reports reward, value
   and uncertainty ``unc(g)`` for every goal.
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
   waypoint, penalising predicted variance along the way. ``act`` executes the first action and
   warm-starts the next plan.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from samil_core.alignment import AlignmentScorer, JointEmbedding
from samil_core.checkpoint import Manifest, load_checkpoint, save_checkpoint
from samil_core.config import SamilConfig
from samil_core.envs import LIDAR_MAX_DIST, nearest_object_distances
from samil_core.goals import GoalPrior, GoalProposer, goal_labels
from samil_core.meta_controller import System, choose_system, confidence
from samil_core.mpc import cem
from samil_core.obfuscation import ObfuscatingEncoder
from samil_core.spuct import Expansion, SearchParams, prune_mask, search
from samil_core.world_model import WorldModel

IDENTITY_POSE = (0.0, 0.0, 1.0, 0.0)
ESCAPE_REACHED = 0.15  # m: a deferral escape waypoint this close counts as reached


def steer(pose: Tensor, target: Tensor) -> Tensor:
    """Proportional steering toward a waypoint. ``pose [B, 4]`` (x, y, cos, sin) and
    ``target [B, 2]`` in the same frame -> actions ``[B, 2]`` (forward, turn) in [-1, 1]."""
    d = target - pose[:, :2]
    c, s = pose[:, 2], pose[:, 3]
    ex, ey = c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]
    bearing = torch.atan2(ey, ex)
    dist = torch.sqrt(ex**2 + ey**2)
    forward = (2.0 * dist * torch.cos(bearing)).clamp(-1.0, 1.0)
    turn = (1.5 * bearing).clamp(-1.0, 1.0)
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
    # deferral escape (``SamilConfig.defer_escape``): ``(goal slot, waypoint [2])`` in the ego
    # frame after ``action`` (by the pose head), to pass as ``escape`` to the next decision
    escape_next: tuple[int, list[float]] | None = None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @property
    def candidate_unc(self) -> np.ndarray:
        """``unc`` of every candidate goal, ``[K]`` in goal order."""
        return np.array([c.unc for c in self.candidates], np.float64)


class SamilAgent(nn.Module):
    """All model parts of one agent; ``state_dict`` is the checkpoint payload."""

    def __init__(self, cfg: SamilConfig | None = None) -> None:
        super().__init__()
        self.cfg = cfg or SamilConfig()
        self.encoder = ObfuscatingEncoder(self.cfg.obs_dim, self.cfg.latent_features)
        self.world_model = WorldModel(self.cfg)
        self.goal_proposer = GoalProposer(self.cfg)
        self.goal_prior = GoalPrior(self.cfg)
        self.joint = JointEmbedding(self.cfg.obs_dim, self.cfg.embed_dim)
        self.scorer = AlignmentScorer()
        self._warm: Tensor | None = None
        self._unc_memory: np.ndarray | None = None
        self._escape: tuple[int, list[float]] | None = None
        self.eval()

    # -- persistence -------------------------------------------------------------------------
    def save(self, path: str | Path, manifest: Manifest) -> Path:
        return save_checkpoint(path, self.state_dict(), self.cfg.to_dict(), manifest)

    @classmethod
    def load(cls, path: str | Path) -> tuple[SamilAgent, Manifest]:
        state, manifest = load_checkpoint(path)
        agent = cls(SamilConfig.from_dict(manifest.config))
        agent.load_state_dict(state)
        return agent, manifest

    # -- imagination -------------------------------------------------------------------------
    def world_model_input(self, obs: Tensor) -> Tensor:
        """``[B, 60] -> [B, cfg.wm_input_dim]``: the standardized observation, then (with
        ``wm_object_distances``) the distance to the closest goal / hazard / vase, mapped from
        [0, LIDAR_MAX_DIST] = [0, 3] m to [-1, 1]."""
        x = self.encoder.standardize(obs)
        if not self.cfg.wm_object_distances:
            return x
        half = LIDAR_MAX_DIST / 2
        return torch.cat([x, nearest_object_distances(obs) / half - 1.0], -1)

    def hidden(self, obs: Tensor) -> Tensor:
        """World-model state of observations: ``[B, 60] -> [B, H]``."""
        return self.world_model.encode(self.world_model_input(obs))

    def search_params(self, simulations: int | None = None) -> SearchParams:
        c = self.cfg
        return SearchParams(
            simulations=c.simulations if simulations is None else simulations,
            c_puct=c.c_puct,
            beta=c.beta,
            unc_threshold=c.unc_threshold,
            strict=c.strict,
            max_depth=c.max_depth,
        )

    @torch.no_grad()
    def imagine_segments(
        self, h: Tensor, pose: Tensor, targets: Tensor
    ) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor]:
        """Steer toward each target for ``segment_steps`` model steps.

        ``h [K, H]``, ``pose [K, 4]``, ``targets [K, 2]`` (root frame) -> discounted reward,
        discount, max unc (all ``[K]``), final hidden ``[K, H]`` and pose ``[K, 4]``.
        """
        wm, gamma = self.world_model, self.cfg.discount
        ret = torch.zeros(h.shape[0])
        disc = torch.ones(h.shape[0])
        unc = torch.zeros(h.shape[0])
        for _ in range(self.cfg.segment_steps):
            h = wm.next(h, steer(pose, targets))
            ret = ret + disc * wm.reward(h)
            disc = disc * gamma * wm.cont(h)
            unc = torch.maximum(unc, wm.unc(h))
            pose = wm.pose(h)
        return ret, disc, unc, h, pose

    @torch.no_grad()
    def expand(self, node: tuple[Tensor, Tensor], sensed_goal: Tensor) -> Expansion:
        """SPUCT ``ExpandFn``: node ``(h [1, H], pose [1, 4])`` -> the K goals out of it."""
        h, pose = node
        local = self.goal_proposer.ring.unsqueeze(0)  # [1, K-1, 2] in the node's frame
        targets = torch.cat([compose(pose, local)[0], sensed_goal], 0)  # [K, 2] root frame
        return self._expansion(h, pose, targets, self._local_goals(pose, targets))

    def _local_goals(self, pose: Tensor, targets: Tensor) -> Tensor:
        """Root-frame ``targets [K, 2]`` in the frame of ``pose [1, 4]`` -> ``[1, K, 2]``."""
        d = targets - pose[:, :2]
        c, s = pose[:, 2:3], pose[:, 3:4]
        return torch.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], -1)

    def _expansion(self, h: Tensor, pose: Tensor, targets: Tensor, local: Tensor) -> Expansion:
        k = targets.shape[0]
        prior = torch.softmax(self.goal_prior(h, local), -1)[0]
        ret, disc, unc, h_next, pose_next = self.imagine_segments(
            h.expand(k, -1), pose.expand(k, -1), targets
        )
        value = self.world_model.value(h_next)
        return Expansion(
            reward=ret.numpy().astype(np.float64),
            discount=disc.numpy().astype(np.float64),
            unc=unc.numpy().astype(np.float64),
            prior=prior.numpy().astype(np.float64),
            value=value.numpy().astype(np.float64),
            embedding=(h_next, pose_next),
        )

    # -- acting ------------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the warm start, the risk memory and the deferral escape (call at episode
        start)."""
        self._warm = None
        self._unc_memory = None
        self._escape = None

    @torch.no_grad()
    def plan(
        self,
        obs: np.ndarray,
        mode: str = "auto",
        simulations: int | None = None,
        generator: torch.Generator | None = None,
        warm_start: Tensor | None = None,
        unc_memory: np.ndarray | None = None,
        escape: tuple[int, list[float]] | None = None,
    ) -> Plan:
        """One decision for a single observation ``[60]``. ``mode``: auto|intuitive|deliberate.
        ``unc_memory [K]``: the previous decision's candidate unc (see ``SamilConfig.unc_memory``;
        ``act`` passes its own). ``escape``: the previous plan's ``escape_next`` (see
        ``SamilConfig.defer_escape``): while the root defers, its slot holds that waypoint and
        is steered to; it ends when reached, or when a safe goal appears."""
        cfg = self.cfg
        obs_t = torch.as_tensor(np.asarray(obs, np.float32)).reshape(1, cfg.obs_dim)
        h = self.hidden(obs_t)
        pose = torch.tensor([IDENTITY_POSE])
        goals = self.goal_proposer(obs_t)  # [1, K, 2]
        if escape is not None and cfg.defer_escape:
            slot, waypoint = escape
            if math.hypot(*waypoint) < ESCAPE_REACHED:
                escape = None
            else:
                goals[0, slot] = torch.as_tensor(waypoint, dtype=goals.dtype)
        root = self._expansion(h, pose, goals[0], goals)
        if unc_memory is not None and cfg.unc_memory > 0:
            root.unc = np.maximum(root.unc, cfg.unc_memory * np.asarray(unc_memory, np.float64))
        params = self.search_params(simulations)
        unc_s = float(root.unc.max())
        system = choose_system(unc_s, cfg.beta, cfg.tau) if mode == "auto" else System(mode)
        if system is System.DELIBERATE and params.simulations > 0:
            res = search(root, lambda node: self.expand(node, goals[0, -1:]), params)
            chosen, defer = res.chosen, res.defer_to_human
            visits, q, pruned = res.visits, res.q, res.pruned
        else:
            system = System.INTUITIVE
            pruned = (
                prune_mask(root.unc, params) if params.strict else np.zeros(len(root.unc), bool)
            )
            defer = params.strict and bool((root.unc > params.unc_threshold).all())
            q = root.reward + root.discount * root.value
            key = q if cfg.intuitive_choice == "model" else root.prior
            masked = np.where(pruned, -np.inf, key)
            chosen = int(np.argmin(root.unc)) if defer else int(np.argmax(masked))
            visits = np.zeros(len(root.prior), np.int64)
        escaping = bool(defer) and cfg.defer_escape
        if escaping and escape is not None:
            chosen = escape[0]
        goal = goals[0, chosen]
        warm = self._warm if warm_start is None else warm_start
        if escaping:
            actions, sub_policy = self.steer_rollout(h, goal)[0], "steer"
        else:
            actions, sub_policy = self._mpc(h, goal, generator, warm)
        labels = goal_labels(cfg)
        return Plan(
            action=actions[0].tolist(),
            actions=actions.tolist(),
            goal_index=chosen,
            goal=goal.tolist(),
            unc=unc_s,
            confidence=confidence(unc_s, cfg.beta),
            system=system.value,
            defer_to_human=bool(defer),
            simulations=int(visits.sum()),
            sub_policy=sub_policy,
            escape_next=self._escape_after(h, actions[0], chosen, goal) if escaping else None,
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
                )
                for g in range(len(root.prior))
            ],
        )

    def _escape_after(
        self, h: Tensor, action: Tensor, slot: int, goal: Tensor
    ) -> tuple[int, list[float]]:
        """The escape waypoint ``goal [2]`` in the ego frame after ``action [2]`` from ``h [1, H]``
        (the pose head's one-step prediction)."""
        wm = self.world_model
        pose = wm.pose(wm.next(h, action.view(1, -1)))
        return slot, self._local_goals(pose, goal.view(1, 2))[0, 0].tolist()

    @torch.no_grad()
    def steer_rollout(self, h: Tensor, goal: Tensor) -> tuple[Tensor, Tensor]:
        """Closed-loop steering toward ``goal [2]`` (ego frame) in the model from ``h [1, H]``
        for ``horizon`` steps -> actions ``[T, 2]`` and predicted variance ``unc [T]``."""
        wm = self.world_model
        pose = torch.tensor([IDENTITY_POSE])
        actions, unc = [], []
        for _ in range(self.cfg.horizon):
            a = steer(pose, goal.view(1, 2))
            h = wm.next(h, a)
            pose = wm.pose(h)
            actions.append(a[0])
            unc.append(wm.unc(h)[0])
        return torch.stack(actions), torch.stack(unc)

    def _mpc(
        self, h: Tensor, goal: Tensor, generator: torch.Generator | None, warm: Tensor | None
    ) -> tuple[Tensor, str]:
        """The sub-policy: ``h [1, H]``, ``goal [2]`` -> actions ``[T, 2]`` and its name.

        With ``steer_when_safe``, the steering rollout (``"steer"``) when its predicted variance
        stays <= ``unc_threshold``; otherwise eq. 6 by CEM with a variance penalty (``"cem"``).
        """
        cfg, wm = self.cfg, self.world_model
        if cfg.steer_when_safe:
            steered, unc = self.steer_rollout(h, goal)
            if float(unc.max()) <= cfg.unc_threshold:
                return steered, "steer"

        def cost(actions: Tensor) -> Tensor:
            hs = wm.rollout(h.expand(actions.shape[0], -1), actions)  # [N, T, H]
            final = wm.pose(hs[:, -1])[:, :2]
            var = wm.unc(hs.flatten(0, 1)).view(actions.shape[0], -1)  # [N, T]
            excess = (var.max(-1).values - cfg.unc_threshold).clamp_min(0.0)
            return (
                ((final - goal) ** 2).sum(-1)
                + cfg.mpc_unc_weight * var.mean(-1)
                + cfg.mpc_unc_barrier * excess
            )

        res = cem(
            cost,
            cfg.horizon,
            cfg.act_dim,
            samples=cfg.mpc_samples,
            iterations=cfg.mpc_iterations,
            elites=cfg.mpc_elites,
            init_std=cfg.mpc_init_std,
            init_mean=warm,
            generator=generator,
        )
        return res.mean, "cem"

    def act(
        self, obs: np.ndarray, mode: str = "auto", generator: torch.Generator | None = None
    ) -> tuple[np.ndarray, Plan]:
        """Plan, execute the first action, keep the shifted plan as the next warm start, the
        candidates' unc as the next risk memory and the deferral escape waypoint."""
        plan = self.plan(
            obs,
            mode=mode,
            generator=generator,
            unc_memory=self._unc_memory,
            escape=self._escape,
        )
        seq = torch.tensor(plan.actions)
        self._warm = torch.cat([seq[1:], seq[-1:]], 0)
        self._unc_memory = plan.candidate_unc
        self._escape = plan.escape_next
        return np.asarray(plan.action, np.float32), plan


def _finite(x: float) -> float:
    x = float(x)
    return x if math.isfinite(x) else 0.0
