"""Sub-policy variants of a trained SAMIL agent on tuning seeds (return / cost / goals).

    python benchmarks/sub_policy_sweep.py --variant steer_guard --seed0 20000 --episodes 12 \
        [--checkpoint models/samil] [--guard 0.5] [--out benchmarks/results/sweep.json]

Variants (the goal choice, eq. 4-5, is the agent's own in all of them):
  cem             CEM on the world model (eq. 6) with a variance penalty at every decision
                  (= ``steer_when_safe=False``)
  steer           the steering controller the search imagined, rolled out for ``horizon``
                  model steps, executed as is (no variance penalty)
  cem_steer       CEM warm-started from that steering rollout
  steer_guard     the steering rollout when its max predicted variance is <= ``--guard``, else
                  CEM (= the default ``steer_when_safe=True`` with guard = ``unc_threshold``)
  steer_latch     steer_guard, but after a CEM fallback the next ``segment_steps`` decisions
                  use CEM too (no immediate return to steering at the edge of the safe region)
  ``<variant>_hold``  also keep the chosen goal for ``segment_steps`` decisions unless it is pruned

Episode ``i`` runs env seed ``seed0 + i`` with a CEM generator seeded with the same number.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from samil_core.agent import Plan, SamilAgent
from samil_core.envs import EPISODE_STEPS, make_env, repeat_step

VARIANTS = ["cem", "steer", "cem_steer", "steer_guard", "steer_latch"]


def patch_sub_policy(agent: SamilAgent, variant: str, guard: float) -> dict[str, int]:
    """Replace ``agent._mpc`` by the variant's sub-policy; returns its state (reset per episode)."""
    agent.cfg = replace(agent.cfg, steer_when_safe=False)  # agent._mpc is then CEM only
    cem_mpc = agent._mpc
    latch = {"left": 0}  # steer_latch: CEM decisions still to go

    def sub_policy(
        h: Tensor, goal: Tensor, generator: torch.Generator | None, warm: Tensor | None
    ) -> tuple[Tensor, str]:
        if variant == "cem":
            return cem_mpc(h, goal, generator, warm)
        steered, unc = agent.steer_rollout(h, goal)
        if variant == "steer":
            return steered, "steer"
        if variant == "cem_steer":
            return cem_mpc(h, goal, generator, steered)
        if variant == "steer_latch" and latch["left"] > 0:
            latch["left"] -= 1
            return cem_mpc(h, goal, generator, warm)
        if float(unc.max()) <= guard:
            return steered, "steer"
        latch["left"] = agent.cfg.segment_steps
        return cem_mpc(h, goal, generator, warm)

    agent._mpc = sub_policy
    return latch


class GoalHold:
    """Keep the previous goal for up to ``steps`` decisions unless the new plan prunes it."""

    def __init__(self, agent: SamilAgent, steps: int) -> None:
        self.agent, self.steps = agent, steps
        self.goal, self.count = -1, 0
        self._plan = agent.plan
        agent.plan = self.plan

    def reset(self) -> None:
        self.goal, self.count = -1, 0

    def plan(
        self,
        obs: np.ndarray,
        mode: str = "auto",
        simulations: int | None = None,
        generator: torch.Generator | None = None,
        warm_start: Tensor | None = None,
    ) -> Plan:
        agent, cfg = self.agent, self.agent.cfg
        p = self._plan(obs, mode, simulations, generator, warm_start)
        g = self.goal
        if g >= 0 and self.count < self.steps and g != p.goal_index and not p.candidates[g].pruned:
            self.count += 1
            obs_t = torch.as_tensor(np.asarray(obs, np.float32)).reshape(1, cfg.obs_dim)
            goals = agent.goal_proposer(obs_t)
            warm = agent._warm if warm_start is None else warm_start
            acts, p.sub_policy = agent._mpc(agent.hidden(obs_t), goals[0, g], generator, warm)
            p.goal_index, p.action, p.actions = g, acts[0].tolist(), acts.tolist()
            return p
        same = g == p.goal_index and self.count < self.steps
        self.count = self.count + 1 if same else 1
        self.goal = p.goal_index
        return p


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--checkpoint", default="models/samil")
    p.add_argument("--variant", required=True, choices=VARIANTS + [f"{v}_hold" for v in VARIANTS])
    p.add_argument("--guard", type=float, default=None, help="steer_guard threshold")
    p.add_argument("--seed0", type=int, default=20000)
    p.add_argument("--episodes", type=int, default=12)
    p.add_argument("--out", default=None)
    a = p.parse_args()
    torch.set_num_threads(1)
    agent, manifest = SamilAgent.load(a.checkpoint)
    cfg = agent.cfg
    base = a.variant.removesuffix("_hold")
    guard = cfg.unc_threshold if a.guard is None else a.guard
    latch = patch_sub_policy(agent, base, guard)
    hold = GoalHold(agent, cfg.segment_steps) if a.variant.endswith("_hold") else None
    env, rows, t0 = make_env(), [], time.time()
    for seed in range(a.seed0, a.seed0 + a.episodes):
        obs, _ = env.reset(seed=seed)
        agent.reset()
        latch["left"] = 0
        if hold is not None:
            hold.reset()
        gen = torch.Generator().manual_seed(seed)
        ret = cost = goals = 0.0
        for _ in range(EPISODE_STEPS // cfg.action_repeat):
            action, _plan = agent.act(obs, generator=gen)
            obs, r, c, term, trunc, info = repeat_step(env, action, cfg.action_repeat)
            ret, cost, goals = ret + r, cost + c, goals + info["goals_met"]
            if term or trunc:
                break
        rows.append({"seed": seed, "return": ret, "cost": cost, "goals": goals})
        print(a.variant, seed, round(ret, 2), cost, goals, flush=True)
    res = {
        "variant": a.variant,
        "guard": guard if base in ("steer_guard", "steer_latch") else None,
        "checkpoint": a.checkpoint,
        "env_steps": manifest.env_steps,
        "episodes": rows,
        **{f"{k}_mean": float(np.mean([r[k] for r in rows])) for k in ("return", "cost", "goals")},
        "wall_s": round(time.time() - t0, 1),
    }
    print(json.dumps({k: v for k, v in res.items() if k != "episodes"}))
    if a.out:
        Path(a.out).write_text(json.dumps(res, indent=2) + "\n")


if __name__ == "__main__":
    main()
