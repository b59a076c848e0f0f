"""``/v1/score`` (eq. 2, batched) and ``/v1/plan`` (one decision, explained)."""

from __future__ import annotations

import time

import anyio
import numpy as np
from fastapi import APIRouter, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import Response
from pydantic import ValidationError

from app import schemas
from app.convert import plan_out, state_scores
from app.deps import RuntimeDep, WriteAccess
from app.errors import ServiceError
from app.routers import WRITE, problems
from app.runtime import ModelRuntime

router = APIRouter(prefix="/v1", tags=["alignment and planning"])


class BatchTooLarge(ServiceError):
    status_code = 413


def _score(raw: bytes, rt: ModelRuntime) -> Response:
    try:  # pydantic-core parses JSON ~3x faster than json.loads for 600k floats
        body = schemas.ScoreRequest.model_validate_json(raw)
    except ValidationError as e:
        raise RequestValidationError(
            [{**err, "loc": ("body", *err["loc"])} for err in e.errors()]
        ) from None
    rt.require_ready()
    n = len(body.observations)
    if n > rt.settings.max_batch:
        raise BatchTooLarge(
            f"batch of {n} observations exceeds the limit of {rt.settings.max_batch}"
            " (SAMIL_MAX_BATCH); split it"
        )
    res, ve = rt.score(np.asarray(body.observations, np.float32), body.value_set)
    out = schemas.ScoreResponse.model_construct(
        value_set=ve.name,
        value_ids=ve.ids,
        a=ve.a,
        threshold=ve.threshold,
        scores=state_scores(res, body.include_cosines),
        model_version=rt.version,
    )
    # serialised by pydantic-core directly: ~10x faster than the generic encoder for 10k rows
    return Response(out.model_dump_json(), media_type="application/json")


@router.post(
    "/score",
    response_model=schemas.ScoreResponse,
    dependencies=[WriteAccess],
    responses=problems(*WRITE, 404, 409, 503),
    openapi_extra={
        "requestBody": {
            "required": True,
            "content": {
                "application/json": {"schema": {"$ref": "#/components/schemas/ScoreRequest"}}
            },
        }
    },
)
async def score(request: Request, rt: RuntimeDep) -> Response:
    """Alignment score ``A(s, V)`` (eq. 2) of every observation under a value set. The body is
    a ``ScoreRequest``; parsing, validation and scoring run in the threadpool."""
    raw = await request.body()
    return await anyio.to_thread.run_sync(_score, raw, rt)


@router.post(
    "/plan",
    response_model=schemas.PlanResponse,
    dependencies=[WriteAccess],
    responses=problems(*WRITE, 404, 503),
)
def plan(body: schemas.PlanRequest, rt: RuntimeDep) -> schemas.PlanResponse:
    """One decision: chosen goal, action sequence, ``unc``, the system that decided (eq. 4),
    ``defer_to_human`` and every candidate goal with visits, Q, prior, uncertainty, pruned."""
    rt.require_ready()
    t0 = time.perf_counter()
    p, alignment, _ = rt.plan(
        np.asarray(body.observation, np.float32),
        body.value_set,
        mode=body.mode,
        simulations=body.simulations,
        seed=body.seed,
        planner=body.planner.overrides() if body.planner else None,
    )
    return schemas.PlanResponse(
        **plan_out(p).model_dump(),
        alignment=state_scores(alignment, True)[0] if alignment is not None else None,
        value_set=body.value_set,
        model_version=rt.version,
        elapsed_ms=(time.perf_counter() - t0) * 1e3,
    )
