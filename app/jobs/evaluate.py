"""``evaluate``: run episodes of SafetyPointGoal1-v0 with a model in the worker (or one Ray task
per episode with ``SAMIL_RAY_ADDRESS``) and compute the paper's metrics with
``samil_core.evaluation.evaluate``, the one evaluation path.

Beside the metrics, each episode run in the worker is recorded for the dashboard's replay
(``samil_core.replay``: the simulator state after every decision and each decision's plan
explanation) as the artifact ``episode-<seed>.json``, and its return and cost are appended to
``curve.jsonl`` in the job directory as the episode ends (``GET /v1/jobs/{id}/curve``). On Ray
(one task per episode) episodes are not recorded.
"""

from __future__ import annotations

import json
import time
from typing import Any

from app.jobs import ray_tasks
from app.jobs.common import StepCounter, job_plan_values, load_agent


def run(ctx: Any) -> dict[str, Any]:
    from samil_core.config import PlannerConfig
    from samil_core.evaluation import eval_seeds, evaluate

    cfg = ctx.config
    episodes, max_steps, mode = int(cfg["episodes"]), int(cfg["max_env_steps"]), cfg["mode"]
    seeds = (
        eval_seeds(episodes)
        if cfg.get("seed") is None
        else [int(cfg["seed"]) + i for i in range(episodes)]
    )
    planner = PlannerConfig().with_overrides(cfg.get("planner") or {})
    ctx.progress(0.0, "loading model", force=True)
    agent, manifest, model_id = load_agent(ctx, cfg.get("model_id"))
    values = job_plan_values(ctx, agent, manifest, model_id, cfg.get("value_set", "default"))
    counter = StepCounter(ctx, episodes * max_steps, "evaluate")

    def on_step(n: int) -> None:
        ctx.check()  # raises when the job was cancelled
        counter(n)

    statements = [] if values is None else list(values.texts)
    curve = ctx.dir / "curve.jsonl"
    curve.unlink(missing_ok=True)  # a re-queued attempt starts its curve again
    recorded: list[int] = []

    def on_episode(seed: int, ep: Any, plans: list[Any] | None) -> None:
        from samil_core.replay import record_episode

        rec = record_episode(
            agent,
            ep,
            plans or [],
            seed,
            mode=mode,
            unc_threshold=float(planner.unc_threshold),
            statements=statements,
        )
        ctx.write_artifact(f"episode-{seed}.json", json.dumps(rec, separators=(",", ":")).encode())
        row = {
            "episode": len(recorded),
            "seed": seed,
            "return": rec["return"],
            "cost": rec["cost"],
            "goals_reached": rec["goals_reached"],
            "env_steps": rec["env_steps"],
        }
        recorded.append(seed)
        with open(curve, "a") as f:
            f.write(json.dumps(row) + "\n")

    t0 = time.perf_counter()
    if ray_tasks.enabled(ctx.settings):
        metrics = ray_tasks.evaluate(ctx, agent, seeds, planner, mode, max_steps, values)
    else:
        metrics = evaluate(
            agent,
            seeds=seeds,
            planner=planner,
            values=values,
            mode=mode,
            max_env_steps=max_steps,
            on_step=on_step,
            on_episode=on_episode,
        )
    wall = time.perf_counter() - t0
    metrics.update(
        model_id=model_id,
        model_name=manifest.name,
        max_env_steps=max_steps,
        full_episodes=max_steps >= 1000,
        wall_s=round(wall, 2),
        env_steps_per_s=round(metrics["env_steps"] / max(wall, 1e-9), 1),
        metrics_source="samil_core.evaluation.evaluate",
        engine="ray" if ray_tasks.enabled(ctx.settings) else "worker",
    )
    ctx.progress(1.0, "evaluated", force=True)
    return metrics
