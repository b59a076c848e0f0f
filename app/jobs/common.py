"""Helpers shared by the jobs: which model to use, a value set as eq. 2 tensors."""

from __future__ import annotations

from pathlib import Path
from typing import Any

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


def value_set_values(ctx: Any, agent: Any, manifest: Any, model_id: str, name: str) -> Any:
    """Value set ``name`` for a job's model: ``(values, a, threshold, source)``, calibrated by
    ``runtime.set_calibration``."""
    from app.runtime import set_calibration
    from samil_core.alignment import Polarity, Value

    with ctx.db.session() as s:
        vs = crud.get_value_set(s, name)
        rows = crud.values_of(s, name)
        if not rows:
            raise ValueError(f"value set '{name}' has no values")
        values = [Value(r.text, Polarity(r.polarity), r.weight) for r in rows]
        return (values, *set_calibration(agent, manifest, model_id, vs, values))


def job_plan_values(ctx: Any, agent: Any, manifest: Any, model_id: str, name: str) -> Any:
    """Plan-time values of value set ``name`` for a job's model (``runtime.build_plan_values``)."""
    from app.runtime import build_plan_values
    from samil_core.text_encoder import shared_text_encoder

    with ctx.db.session() as s:
        vs = crud.get_value_set(s, name)
        rows = crud.values_of(s, name)
        return build_plan_values(
            agent, manifest, model_id, vs, rows, shared_text_encoder(ctx.settings.text_model)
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
