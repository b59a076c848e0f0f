"""Hosted jobs (train, evaluate, distill). The API only queues and reports; a worker runs them."""

from __future__ import annotations

import asyncio
import json
import time
from pathlib import Path
from typing import Annotated

import anyio
from fastapi import APIRouter, Body, Query, Response
from fastapi.responses import FileResponse, StreamingResponse

from app import crud, schemas
from app.convert import job_out
from app.deps import DatabaseDep, DbDep, SettingsDep, WriteAccess
from app.errors import NotFound
from app.routers import WRITE, problems

router = APIRouter(prefix="/v1/jobs", tags=["jobs"])


@router.post(
    "",
    status_code=202,
    response_model=schemas.JobOut,
    dependencies=[WriteAccess],
    responses=problems(*WRITE),
)
def create_job(
    body: Annotated[schemas.JobCreate, Body()], db: DbDep, response: Response
) -> schemas.JobOut:
    """Queue a job; 202 with ``Location: /v1/jobs/{id}``. Follow it with GET or ``/events``."""
    job = crud.create_job(db, body.kind, body.config.model_dump(mode="json"))
    response.headers["Location"] = f"/v1/jobs/{job.id}"
    return job_out(job)


@router.get("", response_model=schemas.JobList, responses=problems(422))
def list_jobs(
    db: DbDep,
    status: schemas.JobStatus | None = None,
    kind: schemas.JobKind | None = None,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
) -> schemas.JobList:
    return schemas.JobList(jobs=[job_out(j) for j in crud.list_jobs(db, status, kind, limit)])


@router.get("/{job_id}", response_model=schemas.JobOut, responses=problems(404))
def get_job(job_id: str, db: DbDep) -> schemas.JobOut:
    return job_out(crud.get_job(db, job_id))


@router.post(
    "/{job_id}/cancel",
    status_code=202,
    response_model=schemas.JobOut,
    dependencies=[WriteAccess],
    responses=problems(401, 403, 404, 409),
)
def cancel_job(job_id: str, db: DbDep) -> schemas.JobOut:
    """Queued: cancelled at once. Running: the worker stops at its next check (about a second)
    and marks it cancelled. Finished: 409."""
    return job_out(crud.cancel_job(db, job_id))


@router.get(
    "/{job_id}/artifacts/{name}",
    response_class=FileResponse,
    responses={
        200: {"content": {"application/octet-stream": {}}, "description": "the file"},
        **problems(404),
    },
)
def get_artifact(job_id: str, name: str, db: DbDep, settings: SettingsDep) -> FileResponse:
    job = crud.get_job(db, job_id)
    for a in job.artifacts or []:
        if a["name"] == name:
            path = Path(a["path"])
            if path.is_file():
                return FileResponse(path, filename=path.name)
            break
    raise NotFound(f"job '{job_id}' has no artifact file '{name}'")


def _sse(event: str, data: dict) -> str:
    return f"event: {event}\ndata: {json.dumps(data, default=str)}\n\n"


@router.get(
    "/{job_id}/events",
    response_class=StreamingResponse,
    responses={
        200: {
            "content": {"text/event-stream": {"schema": {"type": "string"}}},
            "description": "server-sent events: `job` (the JobOut as JSON) whenever status,"
            " progress or message change, a `: keep-alive` comment every 15 s, and a final"
            " `end` event when the job is finished",
        },
        **problems(404, 422),
    },
)
async def job_events(
    job_id: str,
    database: DatabaseDep,
    poll_s: Annotated[float, Query(ge=0.1, le=10.0)] = 0.5,
    timeout_s: Annotated[float, Query(ge=1.0, le=86400.0)] = 3600.0,
) -> StreamingResponse:
    """Stream the job's state as server-sent events until it finishes (or ``timeout_s``)."""

    def read() -> schemas.JobOut:
        with database.session() as s:
            return job_out(crud.get_job(s, job_id))

    first = await anyio.to_thread.run_sync(read)  # 404 before the stream starts

    async def stream():  # noqa: ANN202
        last, job = None, first
        t_end = time.monotonic() + timeout_s
        t_ping = time.monotonic()
        while True:
            key = (job.status, round(job.progress, 4), job.message, job.attempts)
            if key != last:
                yield _sse("job", job.model_dump(mode="json"))
                last, t_ping = key, time.monotonic()
            if job.status in crud.TERMINAL:
                yield _sse("end", {"id": job.id, "status": job.status})
                return
            if time.monotonic() > t_end:
                yield _sse("timeout", {"id": job.id, "status": job.status})
                return
            if time.monotonic() - t_ping > 15:
                yield ": keep-alive\n\n"
                t_ping = time.monotonic()
            await asyncio.sleep(poll_s)
            job = await anyio.to_thread.run_sync(read)

    return StreamingResponse(
        stream(),
        media_type="text/event-stream",
        headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"},
    )
