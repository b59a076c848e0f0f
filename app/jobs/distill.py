"""``distill``: make a value set permanent in the world model (docs/service.md).

The base model keeps its values: the targets are scored by the base model's value record and
the set's statements it did not learn, side by side, each with its own calibration
(``value_library.compose_records``). Fresh exploration
(as in training) is scored with that record by ``targets.record_score``, the rule training
uses, and with the base record alone; the world model is fitted to the base model's
predictions with eq. 1 applied where only the composed record is violated
(``training.distill_world_model``). Before and after, the risk signal's AUROC on held-out
transitions is measured for every value family (``risk_signal.risk_aurocs``).
The result is a new checkpoint in ``<data_dir>/models/distill-<job>`` registered in the model
registry (activate it with ``POST /v1/models/{id}/activate``).
"""

from __future__ import annotations

import time
from typing import Any

from app.jobs.common import StepCounter, load_agent, value_set_values


def distill_record(
    base: dict[str, Any],
    values: list[Any],
    a: float,
    threshold: float,
    name: str,
    text_encoder: Any,
) -> dict[str, Any]:
    """The value record a distilled model learns: the base model's record ``base`` and the
    statements of ``values`` plan time would apply beside it (calibrated ``a``/``threshold``):
    a permission, or a statement outside what the joint embedding knows, is not learned."""
    from samil_core.plan_values import applied_at_plan_time
    from samil_core.targets import DEFAULT_SHARPNESS
    from samil_core.value_library import compose_records, value_set_record

    extra = applied_at_plan_time(values, base, text_encoder)
    if not extra:
        raise ValueError(
            f"value set '{name}' holds no binding statement the model has not learned"
            " (permissions such as '... is fine' constrain nothing; statements outside what"
            " the joint embedding knows are not applied)"
        )
    rec = value_set_record(extra, a, threshold, DEFAULT_SHARPNESS, f"value set '{name}'")
    return compose_records(base, rec) if base.get("statements") else rec


def run(ctx: Any) -> dict[str, Any]:
    from samil_core.checkpoint import Manifest
    from samil_core.risk_signal import HELDOUT_SEED0, heldout_transitions, risk_aurocs
    from samil_core.targets import record_score
    from samil_core.text_encoder import shared_text_encoder
    from samil_core.training import distill_world_model

    cfg = ctx.config
    t0 = time.perf_counter()
    ctx.progress(0.0, "loading model", force=True)
    agent, base_manifest, base_id = load_agent(ctx, cfg.get("model_id"))
    values, a, t, source = value_set_values(ctx, agent, base_manifest, base_id, cfg["value_set"])
    text = shared_text_encoder(ctx.settings.text_model)
    record = distill_record(base_manifest.values, values, a, t, cfg["value_set"], text)
    score = record_score(agent.joint, record, text)
    base = base_manifest.values
    base_score = record_score(agent.joint, base, text) if base.get("statements") else None
    ctx.progress(0.02, "held-out transitions for the risk AUROC")
    heldout = heldout_transitions(cfg["heldout_episodes"], HELDOUT_SEED0, agent.cfg.action_repeat)
    before = risk_aurocs(agent, heldout)
    counter = StepCounter(ctx, cfg["env_steps"], "collecting", span=0.4, offset=0.05)

    def on_update(k: int, losses: dict[str, float]) -> None:
        ctx.progress(
            0.45 + 0.5 * (k + 1) / cfg["updates"],
            f"update {k + 1}/{cfg['updates']}: nll {losses['nll']:.3f}",
        )

    fit = distill_world_model(
        agent,
        lambda obs: score(obs).numpy(),
        None if base_score is None else lambda obs: base_score(obs).numpy(),
        env_steps=cfg["env_steps"],
        updates=cfg["updates"],
        batch_size=cfg["batch_size"],
        seq_len=cfg["seq_len"],
        lr=cfg["lr"],
        seed=cfg["seed"],
        on_step=counter,
        on_update=on_update,
    )
    after = risk_aurocs(agent, heldout)
    model_id = f"distill-{ctx.job_id[:8]}"
    out = (ctx.settings.data_dir / "models" / model_id).resolve()
    metrics = {
        "base_model": base_id,
        "value_set": cfg["value_set"],
        "values": [d["text"] for d in record["statements"]],
        "calibration": {"a": a, "threshold": t, "source": source},
        **fit,
        "risk_auroc": {"before": before, "after": after, "transitions": len(heldout["obs"])},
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
            notes=f"world model of {base_id} distilled on value set '{cfg['value_set']}'",
        ),
    )
    ctx.register_model(model_id, out)
    ctx.add_artifact("checkpoint", out)
    metrics["model_id"] = model_id
    return metrics
