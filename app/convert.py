"""ORM rows and samil_core objects -> response schemas."""

from __future__ import annotations

from typing import Any

from app import crud, schemas
from app.db import JobRow, ModelRow, ValueRow, ValueSetRow


def value_out(r: ValueRow) -> schemas.ValueOut:
    return schemas.ValueOut(
        id=r.id,
        text=r.text,
        polarity=r.polarity,
        weight=r.weight,
        value_set=r.value_set,
        created=r.created,
    )


def value_set_out(vs: ValueSetRow, values: list[ValueRow]) -> schemas.ValueSetOut:
    return schemas.ValueSetOut(
        name=vs.name,
        description=vs.description,
        revision=vs.revision,
        values=[value_out(v) for v in values],
        a=vs.a,
        threshold=vs.threshold,
        calibration=schemas.Calibration(**vs.calibration) if vs.calibration else None,
        created=vs.created,
        updated=vs.updated,
    )


def job_out(j: JobRow) -> schemas.JobOut:
    return schemas.JobOut(
        id=j.id,
        kind=j.kind,
        status=j.status,
        config={k: v for k, v in (j.config or {}).items() if k != crud.OWNER_KEY},
        owner=(j.config or {}).get(crud.OWNER_KEY),
        progress=min(max(float(j.progress or 0.0), 0.0), 1.0),
        message=j.message or "",
        metrics=j.metrics or {},
        artifacts=[schemas.Artifact(**a) for a in (j.artifacts or [])],
        error=j.error,
        cancel_requested=bool(j.cancel_requested),
        attempts=j.attempts or 0,
        worker_id=j.worker_id,
        created=j.created,
        started=j.started,
        finished=j.finished,
        heartbeat=j.heartbeat,
    )


def model_out(m: ModelRow, loaded_id: str | None) -> schemas.ModelOut:
    return schemas.ModelOut(
        id=m.id,
        name=m.name,
        path=m.path,
        source=m.source,
        active=m.active,
        loaded=m.id == loaded_id,
        manifest=m.manifest or {},
        created=m.created,
    )


def plan_dict(p: Any) -> dict[str, Any]:
    """A ``samil_core`` Plan as the ``PlanOut`` JSON object."""
    return {
        "action": p.action,
        "actions": p.actions,
        "goal_index": p.goal_index,
        "goal": p.goal,
        "unc": p.unc,
        "confidence": p.confidence,
        "system": p.system,
        "defer_to_human": p.defer_to_human,
        "simulations": p.simulations,
        "sub_policy": p.sub_policy,
        "candidates": [c.__dict__ for c in p.candidates],
    }
