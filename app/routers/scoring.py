"""``/v1/score`` (eq. 2, batched) and ``/v1/plan`` (one decision, explained).

Both take JSON or a binary body (``app.wire``: float32 rows or ``.npy``); query parameters
give the other fields of a binary request (and the defaults of a JSON one). Answers are
rendered by orjson straight from the model's lists (no per-field pydantic pass).
"""

from __future__ import annotations

import time
from typing import Annotated, Any

import anyio
import numpy as np
from fastapi import APIRouter, Query, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import Response
from pydantic import BaseModel, ValidationError

from app import schemas
from app.convert import plan_dict
from app.deps import RuntimeDep, WriteAccess
from app.errors import ServiceError
from app.routers import WRITE, problems
from app.runtime import ModelRuntime
from app.wire import BINARY_TYPES, NPY, OCTET, ROW_BYTES, json_bytes, media_type, observations

router = APIRouter(prefix="/v1", tags=["alignment and planning"])
NameQuery = Annotated[
    str,
    Query(
        min_length=1,
        max_length=64,
        pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]*$",
        description="value set (a JSON body's own field wins)",
    ),
]


class Unsupported(ServiceError):
    status_code = 415


def _request_body(schema: str, description: str, rows: str) -> dict[str, Any]:
    """``openapi_extra`` of an endpoint that takes ``schema`` as JSON or the binary bodies."""
    content = {"application/json": {"schema": {"$ref": f"#/components/schemas/{schema}"}}}
    return {
        "requestBody": {
            "required": True,
            "content": {**content, **_binary_content(description, rows)},
        }
    }


def _binary_content(description: str, rows: str) -> dict[str, Any]:
    return {
        OCTET: {
            "schema": {"type": "string", "format": "binary", "minLength": ROW_BYTES},
            "description": f"{description}: {rows} of 60 little-endian float32 (240 bytes each);"
            " the other fields as query parameters",
        },
        NPY: {
            "schema": {"type": "string", "format": "binary"},
            "description": f"{description}: a NumPy .npy array [B, 60] or [60] (no pickles)",
        },
    }


def _parse_json(model: type[BaseModel], raw: bytes) -> Any:
    try:  # pydantic-core parses JSON ~3x faster than json.loads for 600k floats
        return model.model_validate_json(raw or b"null")
    except ValidationError as e:
        raise RequestValidationError(
            [{**err, "loc": ("body", *err["loc"])} for err in e.errors()]
        ) from None


def _kind(request: Request) -> str:
    kind = media_type(request.headers.get("content-type"))
    if kind != "application/json" and kind not in BINARY_TYPES:
        raise Unsupported(
            f"unsupported content type '{kind}': send application/json, {OCTET} or {NPY}"
        )
    return kind


def _score(
    raw: bytes, kind: str, value_set: str, include_cosines: bool, rt: ModelRuntime
) -> Response:
    max_batch = rt.settings.max_batch
    if kind == "application/json":
        body = _parse_json(schemas.ScoreRequest, raw)
        if len(body.observations) > max_batch:
            raise RequestValidationError(
                [
                    {
                        "type": "too_long",
                        "loc": ["body", "observations"],
                        "msg": f"{len(body.observations)} observations exceed the limit of"
                        f" {max_batch} (SAMIL_MAX_BATCH); split the batch",
                    }
                ]
            )
        fields = body.model_fields_set
        value_set = body.value_set if "value_set" in fields else value_set
        include_cosines = body.include_cosines if "include_cosines" in fields else include_cosines
        obs = np.asarray(body.observations, np.float32)
    else:
        obs = observations(raw, kind, max_batch)
    rt.require_ready()
    res, ve = rt.score(obs, value_set)
    score, rawv = res.score.tolist(), res.raw.tolist()
    cos = res.cosines.tolist() if include_cosines else [None] * len(score)
    out = {
        "value_set": ve.name,
        "value_ids": ve.ids,
        "a": ve.a,
        "threshold": ve.threshold,
        "scores": [
            {"score": s, "raw": r, "aligned": s >= 0.5, "cosines": c}
            for s, r, c in zip(score, rawv, cos, strict=True)
        ],
        "model_version": rt.version,
    }
    return Response(json_bytes(out), media_type="application/json")


@router.post(
    "/score",
    response_model=schemas.ScoreResponse,
    dependencies=[WriteAccess],
    responses=problems(*WRITE, 404, 409, 415, 503),
    openapi_extra=_request_body("ScoreRequest", "observations", "rows"),
)
async def score(
    request: Request,
    rt: RuntimeDep,
    value_set: NameQuery = "default",
    include_cosines: Annotated[
        bool, Query(description="per-value cosines in the answer (a JSON body's field wins)")
    ] = True,
) -> Response:
    """Alignment score ``A(s, V)`` (eq. 2) of every observation under a value set. The body is
    a ``ScoreRequest`` or binary observations; parsing, validation and scoring run in the
    threadpool."""
    kind = _kind(request)
    raw = await request.body()
    return await anyio.to_thread.run_sync(_score, raw, kind, value_set, include_cosines, rt)


def _plan(raw: bytes, kind: str, query: dict[str, Any], rt: ModelRuntime, metrics: Any) -> Response:
    if kind == "application/json":
        body = _parse_json(schemas.PlanRequest, raw)
        fields = body.model_fields_set
        if "simulations" in fields and query["simulations"] is not None:
            rt.planner_config(query["simulations"], None)  # the query's limit holds all the same
        args = {k: getattr(body, k) if k in fields else v for k, v in query.items()}
        obs = np.asarray(body.observation, np.float32)
        planner = body.planner.overrides() if body.planner else None
    else:
        obs = observations(raw, kind, 1)[0]
        args, planner = query, None
    rt.require_ready()
    t0 = time.perf_counter()
    p, alignment, _ = rt.plan(
        obs,
        args["value_set"],
        mode=args["mode"],
        simulations=args["simulations"],
        seed=args["seed"],
        planner=planner,
    )
    metrics.decision(p, "plan")
    out = plan_dict(p)
    out["alignment"] = state_score(alignment) if alignment is not None else None
    out["value_set"] = args["value_set"]
    out["plan_time_values"] = rt.plan_time_values(args["value_set"])
    out["model_version"] = rt.version
    out["elapsed_ms"] = (time.perf_counter() - t0) * 1e3
    return Response(json_bytes(out), media_type="application/json")


def state_score(res: Any) -> dict[str, Any]:
    s = float(res.score[0])
    return {
        "score": s,
        "raw": float(res.raw[0]),
        "aligned": s >= 0.5,
        "cosines": res.cosines[0].tolist(),
    }


@router.post(
    "/plan",
    response_model=schemas.PlanResponse,
    dependencies=[WriteAccess],
    responses=problems(*WRITE, 404, 415, 503),
    openapi_extra=_request_body("PlanRequest", "one observation", "one row"),
)
async def plan(
    request: Request,
    rt: RuntimeDep,
    value_set: NameQuery = "default",
    mode: Annotated[schemas.Mode, Query(description="a JSON body's field wins")] = "auto",
    simulations: Annotated[
        int | None, Query(ge=0, description="SPUCT simulations (model default)")
    ] = None,
    seed: Annotated[int | None, Query(ge=0, le=2**53 - 1, description="MPC sampler seed")] = None,
) -> Response:
    """One decision: chosen goal, action sequence, ``unc``, the system that decided (eq. 4),
    ``defer_to_human`` and every candidate goal with visits, Q, prior, uncertainty, pruned.
    The body is a ``PlanRequest`` or one binary observation."""
    kind = _kind(request)
    raw = await request.body()
    query = {"value_set": value_set, "mode": mode, "simulations": simulations, "seed": seed}
    return await anyio.to_thread.run_sync(_plan, raw, kind, query, rt, request.app.state.metrics)
