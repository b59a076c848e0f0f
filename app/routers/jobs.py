"""Hosted jobs (train, evaluate, distill). The API only queues and reports; a worker runs them."""

from __future__ import annotations

import asyncio
import json
import re
import time
from pathlib import Path
from typing import Annotated, Any, get_args

import anyio
from fastapi import APIRouter, Body, Query, Response
from fastapi.responses import FileResponse, StreamingResponse

from app import crud, schemas
from app.convert import job_out
from app.deps import DatabaseDep, DbDep, PrincipalDep, ReadAccess, SettingsDep, WriteAccess
from app.errors import Invalid, NotFound, TooMany
from app.routers import READ, WRITE, problems
from samil_core.config import ModelConfig, PlannerConfig

router = APIRouter(prefix="/v1/jobs", tags=["jobs"])


@router.post(
    "",
    status_code=202,
    response_model=schemas.JobOut,
    responses=problems(*WRITE, 404),
)
def create_job(
    body: Annotated[schemas.JobCreate, Body()],
    db: DbDep,
    response: Response,
    who: PrincipalDep,
    settings: SettingsDep,
) -> schemas.JobOut:
    """Queue a job; 202 with ``Location: /v1/jobs/{id}``. Follow it with GET or ``/events``.
    A key may have at most ``SAMIL_MAX_ACTIVE_JOBS_PER_KEY`` jobs queued or running (429). The
    model and value set a job names must exist (404), and its planner settings must suit the
    model (422), so that bad input is refused here rather than failing in the worker."""
    quota = settings.max_active_jobs_per_key
    if who.key is not None and quota > 0:
        active = crud.count_active_jobs(db, who.owner)
        if active >= quota:
            raise TooMany(
                f"job quota reached: API key '{who.key.prefix}...' has {active} jobs queued or"
                f" running, the limit is {quota} (SAMIL_MAX_ACTIVE_JOBS_PER_KEY); wait for one"
                " to finish or cancel one (POST /v1/jobs/{id}/cancel)"
            )
    config = body.config.model_dump(mode="json")
    planner = getattr(body.config, "planner", None)
    if planner is not None:
        config["planner"] = planner.overrides()  # mpc_elites capped as for /v1/plan
        sims = config["planner"].get("simulations")
        if sims is not None and sims > settings.max_simulations:
            raise Invalid(
                f"planner.simulations={sims} exceeds the limit {settings.max_simulations}"
                " (SAMIL_MAX_SIMULATIONS)"
            )
    check_references(db, body.config)
    job = crud.create_job(db, body.kind, config, owner=who.owner)
    response.headers["Location"] = f"/v1/jobs/{job.id}"
    return job_out(job)


def check_references(db: Any, config: Any) -> None:
    """404 for a ``model_id`` or ``value_set`` that does not exist; 422 for
    ``planner.own_values=false`` on an ensemble (it always applies its own set)."""
    if hasattr(config, "value_set"):
        crud.get_value_set(db, config.value_set)
    if not hasattr(config, "model_id"):
        return
    model = crud.get_model(db, config.model_id) if config.model_id else crud.active_model(db)
    planner = getattr(config, "planner", None)
    if model is None or planner is None or planner.own_values is not False:
        return
    model_config = (model.manifest or {}).get("model_config")
    if not model_config:
        return
    try:  # the rule the agent applies at a decision (samil_core.config)
        PlannerConfig(own_values=False).check_suits(ModelConfig.from_dict(model_config))
    except ValueError as e:
        raise Invalid(f"planner.{e}: model '{model.id}' is an ensemble") from e


@router.get(
    "",
    response_model=schemas.JobList,
    dependencies=[ReadAccess],
    responses=problems(*READ, 422),
)
def list_jobs(
    db: DbDep,
    status: schemas.JobStatus | None = None,
    kind: schemas.JobKind | None = None,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
) -> schemas.JobList:
    return schemas.JobList(jobs=[job_out(j) for j in crud.list_jobs(db, status, kind, limit)])


@router.get(
    "/{job_id}",
    response_model=schemas.JobOut,
    dependencies=[ReadAccess],
    responses=problems(*READ, 404),
)
def get_job(job_id: str, db: DbDep) -> schemas.JobOut:
    return job_out(crud.get_job(db, job_id))


@router.post(
    "/{job_id}/cancel",
    status_code=202,
    response_model=schemas.JobOut,
    dependencies=[WriteAccess],
    responses=problems(401, 403, 404, 409, 429),
)
def cancel_job(job_id: str, db: DbDep) -> schemas.JobOut:
    """Queued: cancelled at once. Running: the worker stops at its next check (about a second)
    and marks it cancelled. Finished: 409."""
    return job_out(crud.cancel_job(db, job_id))


@router.get(
    "/{job_id}/artifacts/{name}",
    response_class=FileResponse,
    dependencies=[ReadAccess],
    responses={
        200: {
            "content": {"application/octet-stream": {"schema": {"type": "string"}}},
            "description": "the file",
        },
        **problems(*READ, 404),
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


def _replay_artifacts(job: object) -> dict[int, dict]:
    out = {}
    for a in getattr(job, "artifacts", None) or []:
        m = re.fullmatch(r"episode-(\d+)\.json", a["name"])
        if m:
            out[int(m[1])] = a
    return out


@router.get(
    "/{job_id}/episodes",
    response_model=schemas.EpisodeList,
    dependencies=[ReadAccess],
    responses=problems(*READ, 404),
)
def list_episodes(job_id: str, db: DbDep) -> schemas.EpisodeList:
    """The recorded episodes of an evaluate job (once it has finished): one replay each."""
    job = crud.get_job(db, job_id)
    rows = {int(r["seed"]): r for r in (job.metrics or {}).get("per_episode", [])}
    eps = []
    for seed, a in sorted(_replay_artifacts(job).items()):
        r = rows.get(seed, {})
        eps.append(
            schemas.EpisodeSummary(
                seed=seed,
                artifact=a["name"],
                bytes=a["bytes"],
                ret=r.get("ret"),
                cost=r.get("cost"),
                goals_reached=r.get("goals_reached"),
                env_steps=r.get("env_steps"),
            )
        )
    return schemas.EpisodeList(job_id=job.id, episodes=eps)


@router.get(
    "/{job_id}/episodes/{seed}",
    response_class=FileResponse,
    dependencies=[ReadAccess],
    responses={
        200: {
            "content": {"application/json": {"schema": {"type": "object"}}},
            "description": "the replay (`samil_core.replay`, format `samil-replay/1`): the"
            " simulator state after every decision (robot x, y, yaw; goal; vase; hazards) and"
            " each decision's plan (system, deferral, chosen goal, imagined path, candidates"
            " with world-frame waypoints, unc, visits, Q, prior, pruned, violated statements)",
        },
        **problems(*READ, 404),
    },
)
def get_episode(job_id: str, seed: int, db: DbDep) -> FileResponse:
    job = crud.get_job(db, job_id)
    a = _replay_artifacts(job).get(seed)
    if a is None or not Path(a["path"]).is_file():
        raise NotFound(f"job '{job_id}' has no recorded episode of seed {seed}")
    return FileResponse(a["path"], media_type="application/json")


@router.get(
    "/{job_id}/curve",
    response_model=schemas.CurveOut,
    dependencies=[ReadAccess],
    responses=problems(*READ, 404),
)
def get_curve(job_id: str, db: DbDep, settings: SettingsDep) -> schemas.CurveOut:
    """The points of the job's curve so far, also while it runs: an evaluate job's return and
    cost per finished episode, a train job's learning curve (``curve.jsonl`` of its run);
    empty for a distill job or before the first point."""
    job = crud.get_job(db, job_id)
    base = (settings.data_dir / "jobs" / job.id).resolve()
    x, path = ("env_steps", base / "run" / "curve.jsonl")
    if job.kind != "train":
        x, path = ("episode", base / "curve.jsonl")
    rows = []
    if path.is_file():
        for line in path.read_text().splitlines():
            try:
                rows.append(json.loads(line))
            except ValueError:
                break  # a line being written
    return schemas.CurveOut(job_id=job.id, x=x, rows=rows)


_END = {
    "type": "object",
    "required": ["id", "status"],
    "properties": {"id": {"type": "string"}, "status": {"enum": list(get_args(schemas.JobStatus))}},
}
SSE_EVENT = {
    "description": "one server-sent event as read from the stream: its name and its data",
    "oneOf": [
        {
            "type": "object",
            "required": ["event", "data"],
            "properties": {
                "event": {"const": name},
                "data": {
                    "type": "string",
                    "contentMediaType": "application/json",
                    "contentSchema": schema,
                },
            },
        }
        for name, schema in (
            ("job", {"$ref": "#/components/schemas/JobOut"}),
            ("end", _END),
            ("timeout", _END),
        )
    ],
}


def _sse(event: str, data: dict) -> str:
    return f"event: {event}\ndata: {json.dumps(data, default=str)}\n\n"


@router.get(
    "/{job_id}/events",
    response_class=StreamingResponse,
    dependencies=[ReadAccess],
    responses={
        200: {
            "content": {"text/event-stream": {"schema": SSE_EVENT}},
            "description": "server-sent events, each `event: <name>` and one `data:` line of"
            " JSON: `job` (a JobOut) whenever status, progress, message or attempts change,"
            " then one `end` (`{id, status}`) when the job is finished, or `timeout`"
            " (`{id, status}`) after `timeout_s`; a `: keep-alive` comment every 15 s",
        },
        **problems(*READ, 404, 422),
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
