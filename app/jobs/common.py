"""Helpers shared by the jobs: which model to use, a value set as eq. 2 tensors."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from app import crud


def resolve_model(ctx: Any, model_id: str | None) -> tuple[str, Path]:
    """The requested model, or the active one: ``(id, checkpoint directory)``."""
    with ctx.db.session() as s:
        row = crud.get_model(s, model_id) if model_id else crud.active_model(s)
        if row is None:
            raise RuntimeError("no active model in the registry")
        return row.id, Path(row.path)


def load_agent(ctx: Any, model_id: str | None) -> tuple[Any, Any, str]:
    from samil_core.agent import SamilAgent

    mid, path = resolve_model(ctx, model_id)
    agent, manifest = SamilAgent.load(path)
    agent.eval()
    return agent, manifest, mid


def value_set_score_fn(ctx: Any, agent: Any, name: str, model_id: str) -> tuple[Any, dict]:
    """``score(obs [N, 60], priv) -> A(s, V) [N]`` for a value set (eq. 2, its calibration if
    it was calibrated for this model), and the set as a manifest records it
    (``value_library.value_set_record``)."""
    from samil_core.alignment import Polarity, Value
    from samil_core.joint_training import ValueSetScorer
    from samil_core.text_encoder import shared_text_encoder
    from samil_core.value_library import value_set_record

    with ctx.db.session() as s:
        vs = crud.get_value_set(s, name)
        rows = crud.values_of(s, name)
        cal = vs.calibration or {}
        use_cal = vs.a is not None and vs.threshold is not None and cal.get("model") == model_id
        a = vs.a if use_cal else float(agent.scorer.a)
        t = vs.threshold if use_cal else float(agent.scorer.threshold)
    if not rows:
        raise ValueError(f"value set '{name}' has no values")
    values = [Value(r.text, Polarity(r.polarity), r.weight) for r in rows]
    scorer = ValueSetScorer(agent.joint, values, shared_text_encoder(ctx.settings.text_model), a, t)

    def score(obs: np.ndarray, _priv: np.ndarray | None = None) -> np.ndarray:
        return scorer(obs).score.numpy().astype(np.float32)

    return score, value_set_record(values, a, t, 1.0, f"value set '{name}'")


def job_plan_values(ctx: Any, agent: Any, manifest: Any, model_id: str, name: str) -> Any:
    """Plan-time values of value set ``name`` for a job's model (``runtime.build_plan_values``)."""
    from app.runtime import build_plan_values
    from samil_core.text_encoder import shared_text_encoder

    with ctx.db.session() as s:
        vs = crud.get_value_set(s, name)
        rows = crud.values_of(s, name)
        cal = (vs.a, vs.threshold, (vs.calibration or {}).get("model"))
        return build_plan_values(
            agent, manifest, model_id, rows, cal, shared_text_encoder(ctx.settings.text_model)
        )


class StepCounter:
    """``on_step`` callback for ``run_episode``: progress over total env steps + cancel checks."""

    def __init__(
        self,
        ctx: Any,
        total: int,
        label: str,
        start: int = 0,
        span: float = 1.0,
        offset: float = 0.0,
    ) -> None:
        self.ctx, self.total, self.label = ctx, max(total, 1), label
        self.done, self.span, self.offset = start, span, offset

    def __call__(self, n: int) -> None:
        self.done += n
        frac = self.offset + self.span * self.done / self.total
        self.ctx.progress(frac, f"{self.label}: {self.done}/{self.total} env steps")
