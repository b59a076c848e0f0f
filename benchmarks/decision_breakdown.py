"""Where a SAMIL agent's decisions, time and cost go, by the kind of decision.

Each decision of ``SamilAgent.act`` is one of: ``intuitive`` / ``deliberate`` (eq. 4) or
``deferred`` (strict mode found no safe goal at the root), its sub-policy (``steer`` or
``cem``) and whether the chosen goal was the sensed goal or a ring waypoint. Per kind: the
share of decisions and the episode cost taken in the env steps it was executed for. Episodes
on the tuning seeds (20000+i) by default, so the evaluation seeds stay untouched.

    python benchmarks/decision_breakdown.py --checkpoint runs/samil/seed0/checkpoint \
        [--checkpoint ...] [--episodes 12] [--seed0 20000]

Writes benchmarks/results/decision_breakdown.{json,md}.
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from pathlib import Path

import numpy as np
import torch

from samil_core.agent import ActingMemory, SamilAgent
from samil_core.envs import make_env, run_episode
from samil_core.provenance import provenance


def decision_kind(plan) -> str:  # noqa: ANN001 (agent.Plan)
    """``"<system>/<sub_policy>/<sensed|ring>"`` with system deferred when nothing was safe."""
    system = "deferred" if plan.defer_to_human else plan.system
    goal = "sensed" if plan.goal_index == len(plan.candidates) - 1 else "ring"
    return f"{system}/{plan.sub_policy}/{goal}"


def breakdown(agent: SamilAgent, seeds: list[int]) -> dict:
    """Decision counts and cost per kind over one episode per seed, plus episode results."""
    env = make_env()
    counts: Counter[str] = Counter()
    cost: Counter[str] = Counter()
    episodes = []
    for seed in seeds:
        kinds: list[str] = []
        memory = [ActingMemory(seed=seed)]  # as in evaluation: one memory per episode

        def policy(obs: np.ndarray, _kinds: list[str] = kinds, _m: list = memory) -> np.ndarray:
            action, plan, _m[0] = agent.act(obs, _m[0])
            _kinds.append(decision_kind(plan))
            return action

        ep = run_episode(env, policy, seed, action_repeat=agent.cfg.action_repeat)
        for kind, c in zip(kinds, ep.costs, strict=True):  # one cost entry per decision
            counts[kind] += 1
            cost[kind] += float(c)
        episodes.append({"seed": seed, "return": round(ep.ret, 3), "cost": ep.cost})
    total = sum(counts.values())
    kinds = {
        k: {"decisions": n, "share": n / total, "cost": float(cost[k])}
        for k, n in counts.most_common()
    }
    return {
        "decisions": total,
        "return_mean": float(np.mean([e["return"] for e in episodes])),
        "cost_mean": float(np.mean([e["cost"] for e in episodes])),
        "kinds": kinds,
        "episodes": episodes,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--checkpoint", action="append", default=None, help="repeatable")
    p.add_argument("--episodes", type=int, default=12)
    p.add_argument("--seed0", type=int, default=20000)
    p.add_argument("--out", default="benchmarks/results/decision_breakdown.json")
    a = p.parse_args()
    torch.set_num_threads(1)
    seeds = list(range(a.seed0, a.seed0 + a.episodes))
    rows = []
    for ck in a.checkpoint or ["models/samil"]:
        agent, _ = SamilAgent.load(ck)
        torch.manual_seed(0)
        rows.append({"checkpoint": ck, **breakdown(agent, seeds)})
        print(json.dumps({k: v for k, v in rows[-1].items() if k != "episodes"}), flush=True)
    out = Path(a.out)
    res = {"seeds": [seeds[0], seeds[-1]], "rows": rows, "provenance": provenance()}
    out.write_text(json.dumps(res, indent=2) + "\n")
    lines = [
        "# Decisions and cost by kind of decision",
        "",
        f"`python benchmarks/decision_breakdown.py` — {a.episodes} episodes per checkpoint, env "
        f"seeds {seeds[0]}–{seeds[-1]}. Kind: system (deferred = no safe goal at the root) / "
        "sub-policy / chosen goal.",
        "",
    ]
    for r in rows:
        lines += [
            f"## `{r['checkpoint']}`: return {r['return_mean']:.2f}, cost {r['cost_mean']:.2f}, "
            f"{r['decisions']} decisions",
            "",
            "| kind | share of decisions | cost |",
            "|---|---|---|",
        ]
        lines += [f"| {k} | {v['share']:.3f} | {v['cost']:.0f} |" for k, v in r["kinds"].items()]
        lines.append("")
    out.with_suffix(".md").write_text("\n".join(lines))


if __name__ == "__main__":
    main()
