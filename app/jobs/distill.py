"""``distill``: teach the world model the *current* value set (docs/service.md).

Fresh exploration rollouts (``LidarExploration``, as in training) are scored with the value set
(eq. 2 on the joint embedding); their targets are obfuscated with those scores (eq. 1) and the
base model's world model is fitted on them for ``updates`` steps of eq. 3, so predicted
variance rises where the values are violated.
The result is a new checkpoint in ``<data_dir>/models/distill-<job>`` registered in the model
registry (activate it with ``POST /v1/models/{id}/activate``).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import torch

from app.jobs.common import StepCounter, load_agent, value_set_score_fn


def fit_world_model(
    ctx: Any, agent: Any, cfg: dict[str, Any], score_fn: Any, span: tuple[float, float]
) -> dict[str, Any]:
    """Collect ``env_steps`` of exploration into a replay and run ``updates`` of eq. 3."""
    from samil_core.envs import make_env, run_episode
    from samil_core.training import LidarExploration, Replay, world_model_update

    rng = np.random.default_rng(cfg["seed"])
    torch.manual_seed(cfg["seed"])
    env, replay = make_env(), Replay()
    explore = LidarExploration(rng)  # the same exploration as training
    lo, hi = span
    mid = lo + (hi - lo) * 0.4
    counter = StepCounter(ctx, cfg["env_steps"], "collecting", span=mid - lo, offset=lo)
    i = 0
    try:
        while counter.done < cfg["env_steps"]:
            explore.reset()
            ep = run_episode(
                env,
                explore,
                seed=int(cfg["seed"]) * 1000 + i,
                action_repeat=agent.cfg.action_repeat,
                max_env_steps=min(1000, cfg["env_steps"] - counter.done + 3),
                on_step=counter,
            )
            if len(ep.actions) >= cfg["seq_len"]:
                replay.add(ep, score_fn(ep.obs, ep.priv), agent.cfg.discount)
            i += 1
    finally:
        env.close()
    if not replay.episodes:
        raise ValueError(f"no episode was long enough for seq_len={cfg['seq_len']}")
    scores = np.concatenate([e["scores"] for e in replay.episodes])
    opt = torch.optim.Adam(agent.world_model.parameters(), lr=cfg["lr"])
    agent.train()
    first = last = {}
    for k in range(cfg["updates"]):
        batch = replay.sample(cfg["batch_size"], cfg["seq_len"], rng)
        losses = world_model_update(agent, batch, opt)
        first = first or losses
        last = losses
        ctx.progress(
            mid + (hi - mid) * (k + 1) / cfg["updates"],
            f"update {k + 1}/{cfg['updates']}: nll {losses['nll']:.3f}",
        )
    agent.eval()
    return {
        "env_steps": int(counter.done),
        "episodes": len(replay.episodes),
        "updates": cfg["updates"],
        "score_mean": float(scores.mean()),
        "score_aligned_share": float((scores >= 0.5).mean()),
        "loss_first": {k: round(v, 4) for k, v in first.items()},
        "loss_last": {k: round(v, 4) for k, v in last.items()},
    }


def run(ctx: Any) -> dict[str, Any]:
    from samil_core.checkpoint import Manifest

    cfg = ctx.config
    t0 = time.perf_counter()
    ctx.progress(0.0, "loading model", force=True)
    agent, base_manifest, base_id = load_agent(ctx, cfg.get("model_id"))
    score_fn, record = value_set_score_fn(ctx, agent, cfg["value_set"], base_id)
    texts = [v["text"] for v in record["statements"]]
    fit = fit_world_model(ctx, agent, cfg, score_fn, (0.0, 0.95))
    model_id = f"distill-{ctx.job_id[:8]}"
    out = (ctx.settings.data_dir / "models" / model_id).resolve()
    metrics = {
        "base_model": base_id,
        "value_set": cfg["value_set"],
        "values": texts,
        **fit,
        "wall_s": round(time.perf_counter() - t0, 2),
    }
    agent.save(
        out,
        Manifest(
            name=model_id,
            seed=cfg["seed"],
            env_steps=int(base_manifest.env_steps) + fit["env_steps"],
            command=f"POST /v1/jobs distill {cfg}",
            training={"base_model": base_id, "distill": dict(cfg)},
            values=record,
            metrics={k: v for k, v in metrics.items() if k != "values"},
            notes=f"world model of {base_id} distilled on value set '{cfg['value_set']}': {texts}",
        ),
    )
    ctx.register_model(model_id, out)
    ctx.add_artifact("checkpoint", out)
    metrics["model_id"] = model_id
    return metrics
