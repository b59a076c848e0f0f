"""p50/p99 latency of one ``SamilAgent.act()`` at default settings on this CPU.

Usage: python benchmarks/decision_latency.py [--checkpoint models/samil] [--decisions 300]
Writes benchmarks/results/decision_latency.json (``--out``: another file).
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np
import torch

from samil_core.agent import ActingMemory, SamilAgent
from samil_core.config import PlannerConfig
from samil_core.envs import make_env, repeat_step
from samil_core.provenance import provenance

OUT = Path(__file__).parent / "results" / "decision_latency.json"


def values_side_by_side(
    agent: SamilAgent, planner: PlannerConfig, args: argparse.Namespace
) -> dict:
    """Decisions in mode ``auto`` with and without a request-time value set (the ten held-out
    vase statements, ``benchmarks/new_values.py``'s ``vase_both`` row), alternating on the same
    observations, so that the ratio of the two p50s is measured side by side."""
    from new_values import ROWS  # benchmarks/ is on sys.path when run as a script

    from samil_core.plan_values import PlanValues
    from samil_core.text_encoder import shared_text_encoder

    values = ROWS["vase_both"][0]
    pv = PlanValues(
        agent.joint, values, shared_text_encoder(), agent.scorer.a, agent.scorer.threshold
    )
    env = make_env()
    obs, _ = env.reset(seed=args.seed + 1)
    memory = ActingMemory(seed=args.seed)
    base, with_values = [], []
    for i in range(args.decisions + 10):
        t0 = time.perf_counter()
        agent.plan(obs, memory, planner, "auto")
        t1 = time.perf_counter()
        action, _, memory = agent.act(obs, memory, planner, "auto", pv)
        t2 = time.perf_counter()
        if i >= 10:
            base.append((t1 - t0) * 1000)
            with_values.append((t2 - t1) * 1000)
        obs, _, _, term, trunc, _ = repeat_step(env, action, agent.cfg.action_repeat)
        if term or trunc:
            obs, _ = env.reset()
    p50 = float(np.percentile(with_values, 50)), float(np.percentile(base, 50))
    return {
        "p50_ms": round(p50[0], 2),
        "p99_ms": round(float(np.percentile(with_values, 99)), 2),
        "default_p50_ms": round(p50[1], 2),
        "p50_ratio_to_default": round(p50[0] / p50[1], 3),
        "values": [v.text for v in values],
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--checkpoint", default="models/samil")
    p.add_argument("--decisions", type=int, default=300)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=OUT)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    agent, manifest = SamilAgent.load(args.checkpoint)
    env = make_env()
    obs, _ = env.reset(seed=args.seed)
    planner = PlannerConfig()
    per_mode: dict[str, dict] = {}
    for mode in ("auto", "intuitive", "deliberate"):
        memory = ActingMemory(seed=args.seed)
        times, systems = [], []
        for i in range(args.decisions + 10):
            t0 = time.perf_counter()
            action, plan, memory = agent.act(obs, memory, planner, mode)
            dt = time.perf_counter() - t0
            if i >= 10:  # warm-up
                times.append(dt * 1000)
                systems.append(plan.system)
            obs, _, _, term, trunc, _ = repeat_step(env, action, agent.cfg.action_repeat)
            if term or trunc:
                obs, _ = env.reset()
        ms = np.asarray(times)
        per_mode[mode] = {
            "p50_ms": round(float(np.percentile(ms, 50)), 2),
            "p99_ms": round(float(np.percentile(ms, 99)), 2),
            "mean_ms": round(float(ms.mean()), 2),
            "deliberate_share": round(systems.count("deliberate") / len(systems), 3),
        }
    per_mode["auto_with_values"] = values_side_by_side(agent, planner, args)
    c, pc = agent.cfg, planner
    result = {
        "checkpoint": args.checkpoint,
        "model": manifest.name,
        "decisions": args.decisions,
        "torch_threads": args.threads,
        "settings": {
            "simulations": pc.simulations,
            "max_depth": pc.max_depth,
            "segment_steps": pc.segment_steps,
            "goals": c.num_goals,
            "mpc_samples": pc.mpc_samples,
            "mpc_iterations": pc.mpc_iterations,
            "horizon": pc.horizon,
            "hidden_dim": c.hidden_dim,
        },
        "modes": per_mode,
        "cpu": platform.processor() or platform.machine(),
        "torch": torch.__version__,
        "provenance": provenance(planner=planner.to_dict()),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(per_mode, indent=2))


if __name__ == "__main__":
    main()
