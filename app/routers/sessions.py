"""Sessions for remote agents stepping an episode; the database keeps the planner's state, so
any API process serves any session."""

from __future__ import annotations

import time

import numpy as np
from fastapi import APIRouter, Request, Response

from app import crud, schemas
from app.db import SessionRow, utcnow
from app.deps import DbDep, ReadAccess, RuntimeDep, WriteAccess
from app.routers import READ, WRITE, problems
from app.runtime import ModelRuntime
from app.wire import json_bytes

router = APIRouter(prefix="/v1/sessions", tags=["sessions"])


def session_out(s: SessionRow, rt: ModelRuntime) -> schemas.SessionOut:
    left = (s.expires - utcnow()).total_seconds()
    return schemas.SessionOut(
        id=s.id,
        value_set=s.value_set,
        mode=s.mode,
        simulations=s.simulations,
        seed=s.seed,
        action_repeat=int(rt.agent.cfg.action_repeat),
        steps=s.steps,
        episode_return=s.episode_return,
        episode_cost=s.episode_cost,
        model_version=rt.version,
        created=s.created,
        expires_in_s=max(left, 0.0),
    )


@router.post(
    "",
    status_code=201,
    response_model=schemas.SessionOut,
    dependencies=[WriteAccess],
    responses=problems(*WRITE, 404, 429, 503),
)
def create_session(
    body: schemas.SessionCreate, rt: RuntimeDep, response: Response
) -> schemas.SessionOut:
    """Start an episode. Repeat each returned action ``action_repeat`` env steps."""
    planner = body.planner.overrides() if body.planner else None
    sess = rt.create_session(body.value_set, body.mode, body.simulations, body.seed, planner)
    response.headers["Location"] = f"/v1/sessions/{sess.id}"
    return session_out(sess, rt)


@router.get(
    "/{session_id}",
    response_model=schemas.SessionOut,
    dependencies=[ReadAccess],
    responses=problems(*READ, 404, 503),
)
def get_session(session_id: str, db: DbDep, rt: RuntimeDep) -> schemas.SessionOut:
    rt.require_ready()
    return session_out(crud.get_session(db, session_id), rt)


@router.post(
    "/{session_id}/act",
    response_model=schemas.ActResponse,
    dependencies=[WriteAccess],
    responses=problems(*WRITE, 404, 409, 503),
)
def act(session_id: str, body: schemas.ActRequest, rt: RuntimeDep, request: Request) -> Response:
    """The next action for the session's current observation (and its plan). ``reward`` and
    ``cost`` of the previous action are optional bookkeeping. Send ``step`` to make retries
    safe: a repeat of the step already answered gets that answer again (``replayed``)."""
    t0 = time.perf_counter()
    obs = np.asarray(body.observation, np.float32)
    answer, p = rt.act(session_id, obs, body.reward, body.cost, body.step)
    if p is not None:
        request.app.state.metrics.decision(p, "session")
    out = {**answer, "elapsed_ms": (time.perf_counter() - t0) * 1e3}
    return Response(json_bytes(out), media_type="application/json")


@router.delete(
    "/{session_id}",
    status_code=204,
    dependencies=[WriteAccess],
    responses=problems(401, 403, 404, 429),
)
def delete_session(session_id: str, db: DbDep) -> Response:
    crud.delete_session(db, session_id)
    return Response(status_code=204)
