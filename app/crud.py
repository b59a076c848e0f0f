"""Database operations used by the routers and the worker (one place for the SQL)."""

from __future__ import annotations

import datetime as dt
from pathlib import Path
from typing import Any

from sqlalchemy import delete, func, select, update
from sqlalchemy.orm import Session
from sqlalchemy.orm.attributes import set_committed_value

from app.db import (  # noqa: F401
    ApiKeyRow,
    JobRow,
    ModelRow,
    SessionRow,
    ValueRow,
    ValueSetRow,
    utcnow,
)
from app.errors import Conflict, NotFound, TooMany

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


def stamp(row: ValueSetRow) -> tuple[int, Any]:
    """What identifies a value set's contents: its revision and creation time (a set deleted
    and created again starts at revision 0)."""
    return row.revision, row.created


def value_set_stamp(s: Session, name: str) -> tuple[int, Any]:
    """``stamp`` of set ``name``, read as two columns, not the row: caches check it on every
    request."""
    row = s.execute(
        select(ValueSetRow.revision, ValueSetRow.created).where(ValueSetRow.name == name)
    ).first()
    if row is None:
        raise NotFound(f"value set '{name}' does not exist (create it with POST /v1/value-sets)")
    return row[0], row[1]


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


def _get(s: Session, table: type, key: str, missing: str) -> Any:
    """The row of ``table`` with primary key ``key``, else 404 with ``missing``."""
    row = s.get(table, key)
    if row is None:
        raise NotFound(missing)
    return row


def get_value(s: Session, value_id: str) -> ValueRow:
    return _get(s, ValueRow, value_id, f"value '{value_id}' does not exist")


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
    return _get(s, JobRow, job_id, f"job '{job_id}' does not exist")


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
    missing = f"model '{model_id}' does not exist (GET /v1/models lists them)"
    return _get(s, ModelRow, model_id, missing)


def active_model(s: Session) -> ModelRow | None:
    return s.scalars(select(ModelRow).where(ModelRow.active.is_(True))).first()


def set_active(s: Session, model_id: str) -> ModelRow:
    row = get_model(s, model_id)
    s.execute(update(ModelRow).where(ModelRow.id != model_id).values(active=False))
    row.active = True
    s.commit()
    return row


# -- sessions ----------------------------------------------------------------------------------
def create_session(
    s: Session, ttl_s: float, max_sessions: int, memory: dict[str, Any], **fields: Any
) -> SessionRow:
    """A new session row (expired ones are deleted first; 429 above ``max_sessions``)."""
    now = utcnow()
    s.execute(delete(SessionRow).where(SessionRow.expires < now))
    n = int(s.scalar(select(func.count()).select_from(SessionRow)) or 0)
    if n >= max_sessions:
        s.commit()
        raise TooMany(
            f"{n} sessions are open (SAMIL_MAX_SESSIONS); delete finished ones with"
            " DELETE /v1/sessions/{id}"
        )
    row = SessionRow(
        memory=memory, created=now, updated=now, expires=now + dt.timedelta(seconds=ttl_s), **fields
    )
    s.add(row)
    s.commit()
    return row


def get_session(s: Session, session_id: str, lock: bool = False) -> SessionRow:
    """The session's row; ``lock`` holds it (``SELECT ... FOR UPDATE`` on PostgreSQL, nothing on
    SQLite, where :func:`save_step` compares ``version``) until the transaction ends."""
    q = select(SessionRow).where(SessionRow.id == session_id)
    row = s.scalars(q.with_for_update() if lock else q).first()
    if row is None or row.expires < utcnow():
        raise NotFound(f"session '{session_id}' does not exist or expired")
    return row


_STEPPED = ("memory", "steps", "episode_return", "episode_cost", "version", "updated", "expires")


def save_step(
    s: Session,
    row: SessionRow,
    memory: dict[str, Any],
    reward: float,
    cost: float,
    ttl_s: float,
    answer: dict[str, Any],
) -> bool:
    """Record one decision and its ``answer`` if nobody stepped the session since ``row`` was
    read (compare-and-set on ``version``); False means a concurrent step won and this one must
    be planned again."""
    now = utcnow()
    new = s.execute(
        update(SessionRow)
        .where(SessionRow.id == row.id, SessionRow.version == row.version)
        .values(
            memory=memory,
            last_act=answer,
            steps=SessionRow.steps + 1,
            episode_return=SessionRow.episode_return + reward,
            episode_cost=SessionRow.episode_cost + cost,
            version=SessionRow.version + 1,
            updated=now,
            expires=now + dt.timedelta(seconds=ttl_s),
        )
        .returning(*(getattr(SessionRow, k) for k in _STEPPED))
        .execution_options(synchronize_session=False)
    ).first()
    s.commit()
    if new is None:
        return False
    for key, value in zip(_STEPPED, new, strict=True):  # this step's values, not a later one's
        set_committed_value(row, key, value)
    return True


def delete_session(s: Session, session_id: str) -> None:
    if not s.execute(delete(SessionRow).where(SessionRow.id == session_id)).rowcount:
        raise NotFound(f"session '{session_id}' does not exist or expired")
    s.commit()


def count_sessions(s: Session) -> int:
    q = select(func.count()).select_from(SessionRow).where(SessionRow.expires >= utcnow())
    return int(s.scalar(q) or 0)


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
