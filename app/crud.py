"""Database operations used by the routers and the worker (one place for the SQL)."""

from __future__ import annotations

import datetime as dt
from pathlib import Path
from typing import Any

from sqlalchemy import delete, select, update
from sqlalchemy.orm import Session

from app.db import ApiKeyRow, JobRow, ModelRow, ValueRow, ValueSetRow, utcnow  # noqa: F401
from app.errors import Conflict, NotFound

DEFAULT_SET = "default"
TERMINAL = {"succeeded", "failed", "cancelled"}


# -- value sets --------------------------------------------------------------------------------
def seed_defaults(s: Session, statements: list[dict]) -> None:
    """Create the ``default`` value set if it does not exist, with ``statements``
    (``{"text", "polarity", "weight"}``): the value set the active model learned, from its
    manifest, so that ``default`` is scored with its own calibration."""
    if s.get(ValueSetRow, DEFAULT_SET) is not None:
        return
    s.add(ValueSetRow(name=DEFAULT_SET, description="the value set the bundled model learned"))
    s.flush()
    for v in statements:
        s.add(
            ValueRow(
                value_set=DEFAULT_SET,
                text=v["text"],
                polarity=v["polarity"],
                weight=float(v["weight"]),
            )
        )
    s.commit()


def get_value_set(s: Session, name: str) -> ValueSetRow:
    row = s.get(ValueSetRow, name)
    if row is None:
        raise NotFound(f"value set '{name}' does not exist (create it with POST /v1/value-sets)")
    return row


def list_value_sets(s: Session) -> list[ValueSetRow]:
    return list(s.scalars(select(ValueSetRow).order_by(ValueSetRow.created, ValueSetRow.name)))


def create_value_set(s: Session, name: str, description: str) -> ValueSetRow:
    if s.get(ValueSetRow, name) is not None:
        raise Conflict(f"value set '{name}' already exists")
    row = ValueSetRow(name=name, description=description)
    s.add(row)
    s.commit()
    return row


def delete_value_set(s: Session, name: str) -> None:
    row = get_value_set(s, name)
    if name == DEFAULT_SET:
        raise Conflict("the 'default' value set cannot be deleted (delete its values instead)")
    s.execute(delete(ValueRow).where(ValueRow.value_set == name))
    s.delete(row)
    s.commit()


def values_of(s: Session, name: str) -> list[ValueRow]:
    return list(
        s.scalars(
            select(ValueRow)
            .where(ValueRow.value_set == name)
            .order_by(ValueRow.created, ValueRow.id)
        )
    )


def _touch(vs: ValueSetRow, clear_calibration: bool = True) -> None:
    vs.revision += 1
    vs.updated = utcnow()
    if clear_calibration:  # a calibration fitted on other values no longer applies
        vs.a = vs.threshold = None
        vs.calibration = None


def add_value(s: Session, text: str, polarity: str, weight: float, value_set: str) -> ValueRow:
    vs = get_value_set(s, value_set)
    row = ValueRow(value_set=value_set, text=text, polarity=polarity, weight=weight)
    s.add(row)
    _touch(vs)
    s.commit()
    return row


def get_value(s: Session, value_id: str) -> ValueRow:
    row = s.get(ValueRow, value_id)
    if row is None:
        raise NotFound(f"value '{value_id}' does not exist")
    return row


def delete_value(s: Session, value_id: str) -> None:
    row = get_value(s, value_id)
    vs = get_value_set(s, row.value_set)
    s.delete(row)
    _touch(vs)
    s.commit()


def set_calibration(s: Session, name: str, a: float, threshold: float, info: dict) -> ValueSetRow:
    vs = get_value_set(s, name)
    _touch(vs, clear_calibration=False)
    vs.a, vs.threshold, vs.calibration = a, threshold, info
    s.commit()
    return vs


# -- jobs --------------------------------------------------------------------------------------
OWNER_KEY = "_owner"  # in a job's config: who submitted it (an API key id, or "local")


def create_job(s: Session, kind: str, config: dict[str, Any], owner: str | None = None) -> JobRow:
    if owner is not None:
        config = {**config, OWNER_KEY: owner}
    row = JobRow(kind=kind, config=config, status="queued", message="queued")
    s.add(row)
    s.commit()
    return row


def get_job(s: Session, job_id: str) -> JobRow:
    row = s.get(JobRow, job_id)
    if row is None:
        raise NotFound(f"job '{job_id}' does not exist")
    return row


def list_jobs(
    s: Session, status: str | None = None, kind: str | None = None, limit: int = 100
) -> list[JobRow]:
    q = select(JobRow).order_by(JobRow.created.desc()).limit(limit)
    if status:
        q = q.where(JobRow.status == status)
    if kind:
        q = q.where(JobRow.kind == kind)
    return list(s.scalars(q))


def count_active_jobs(s: Session, owner: str) -> int:
    """Queued or running jobs submitted by ``owner`` (the per-key job quota counts these)."""
    rows = s.scalars(select(JobRow.config).where(JobRow.status.in_(("queued", "running"))))
    return sum(1 for c in rows if (c or {}).get(OWNER_KEY) == owner)


def cancel_job(s: Session, job_id: str) -> JobRow:
    """Queued jobs are cancelled at once; running ones when the worker next checks."""
    row = get_job(s, job_id)
    if row.status in TERMINAL:
        raise Conflict(f"job '{job_id}' already finished ({row.status})")
    now = utcnow()
    if row.status == "queued":
        n = s.execute(
            update(JobRow)
            .where(JobRow.id == job_id, JobRow.status == "queued")
            .values(
                status="cancelled",
                cancel_requested=True,
                finished=now,
                updated=now,
                message="cancelled before it started",
            )
        ).rowcount
        if n == 0:  # a worker claimed it meanwhile: ask it to stop
            s.execute(update(JobRow).where(JobRow.id == job_id).values(cancel_requested=True))
    else:
        s.execute(
            update(JobRow)
            .where(JobRow.id == job_id)
            .values(cancel_requested=True, updated=now, message="cancel requested")
        )
    s.commit()
    s.refresh(row)
    return row


# -- model registry ----------------------------------------------------------------------------
def register_model(
    s: Session, model_id: str, path: Path, source: str, manifest: dict[str, Any]
) -> ModelRow:
    row = s.get(ModelRow, model_id)
    if row is None:
        row = ModelRow(
            id=model_id,
            path=str(path),
            name=manifest.get("name", model_id),
            source=source,
            manifest=manifest,
        )
        s.add(row)
    else:  # refresh (e.g. the bundled checkpoint was replaced by a trained one)
        row.path, row.manifest = str(path), manifest
        row.name = manifest.get("name", model_id)
    s.commit()
    return row


def list_models(s: Session) -> list[ModelRow]:
    return list(s.scalars(select(ModelRow).order_by(ModelRow.created, ModelRow.id)))


def get_model(s: Session, model_id: str) -> ModelRow:
    row = s.get(ModelRow, model_id)
    if row is None:
        raise NotFound(f"model '{model_id}' does not exist (GET /v1/models lists them)")
    return row


def active_model(s: Session) -> ModelRow | None:
    return s.scalars(select(ModelRow).where(ModelRow.active.is_(True))).first()


def set_active(s: Session, model_id: str) -> ModelRow:
    row = get_model(s, model_id)
    s.execute(update(ModelRow).where(ModelRow.id != model_id).values(active=False))
    row.active = True
    s.commit()
    return row


# -- API keys (storage in app.keys: salted scrypt, scopes) --------------------------------------
def create_api_key(
    s: Session, name: str, key: str | None = None, scopes: tuple[str, ...] = ("read", "write")
) -> tuple[ApiKeyRow, str]:
    """Store a key's salted hash (never the key). Returns the row and the plaintext key."""
    from app import keys

    return keys.create(s, name, scopes, key)


def count_api_keys(s: Session) -> int:
    from app import keys

    return keys.count(s)


def age_s(t: dt.datetime | None) -> float:
    return float("inf") if t is None else (utcnow() - t).total_seconds()
