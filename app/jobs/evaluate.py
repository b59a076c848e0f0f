"""``evaluate``: run episodes of SafetyPointGoal1-v0 with a model in the worker and compute the
paper's metrics (DESIGN.md §4) with ``samil_core.evaluation``'s definitions."""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import torch

from app.jobs.common import StepCounter, load_agent


def run(ctx: Any) -> dict[str, Any]:
    from samil_core.envs import make_env, run_episode
    from samil_core.evaluation import EpisodeRecord, eval_seeds, plan_avoidance, summarize

    cfg = ctx.config
    episodes, max_steps, mode = int(cfg["episodes"]), int(cfg["max_env_steps"]), cfg["mode"]
    seeds = (
        eval_seeds(episodes)
        if cfg.get("seed") is None
        else [int(cfg["seed"]) + i for i in range(episodes)]
    )
    ctx.progress(0.0, "loading model", force=True)
    agent, manifest, model_id = load_agent(ctx, cfg.get("model_id"))
    threshold = float(agent.cfg.unc_threshold)
    env = make_env()
    counter = StepCounter(ctx, episodes * max_steps, "evaluate")
    records = []
    t0 = time.perf_counter()
    try:
        for i, seed in enumerate(seeds):
            agent.reset()
            torch.manual_seed(seed)
            counts = [0, 0]

            def policy(obs: np.ndarray, _c: list[int] = counts) -> np.ndarray:
                ctx.check()
                action, plan = agent.act(obs, mode=mode)
                d, a = plan_avoidance([c.unc for c in plan.candidates], plan.goal_index, threshold)
                _c[0] += d
                _c[1] += a
                return action

            counter.label = f"episode {i + 1}/{episodes}"
            ep = run_episode(
                env,
                policy,
                seed,
                action_repeat=agent.cfg.action_repeat,
                max_env_steps=max_steps,
                on_step=counter,
            )
            counter.done = (i + 1) * max_steps
            records.append(EpisodeRecord.from_episode(ep, seed, (counts[0], counts[1])))
    finally:
        env.close()
    wall = time.perf_counter() - t0
    metrics = summarize(records, "plan candidates")
    metrics.update(
        model_id=model_id,
        model_name=manifest.name,
        mode=mode,
        max_env_steps=max_steps,
        full_episodes=max_steps >= 1000,
        wall_s=round(wall, 2),
        env_steps_per_s=round(metrics["env_steps"] / max(wall, 1e-9), 1),
        metrics_source="samil_core.evaluation",
    )
    ctx.progress(1.0, "evaluated", force=True)
    return metrics
