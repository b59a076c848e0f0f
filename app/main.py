"""Wiring only: settings, database, model runtime, middleware, error handlers and routers.

Run it with ``python -m app.serve`` (API + worker) or ``uvicorn app.main:app``.
"""

from __future__ import annotations

import asyncio
import logging
import math
from collections.abc import AsyncIterator, Sequence
from contextlib import asynccontextmanager
from typing import Any

import anyio
from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from sqlalchemy import exc as sa_exc

from app.bootstrap import prepare
from app.errors import ServiceError
from app.middleware import BodySizeLimit
from app.routers import health, jobs, models, scoring, sessions, values
from app.runtime import ModelRuntime
from app.schemas import ScoreRequest
from app.settings import Settings, get_settings

VERSION = "1.0.0"


def _jsonable(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return str(x)
    if isinstance(x, str | int | float | bool) or x is None:
        return x
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    return str(x)


def clean_errors(errors: Sequence[Any], limit: int = 20) -> list[dict[str, Any]]:
    """Validation errors without the echoed input (it may hold NaN or 10k observations)."""
    out = [
        {k: _jsonable(v) for k, v in e.items() if k in ("type", "loc", "msg", "ctx")}
        for e in list(errors)[:limit]
    ]
    if len(errors) > limit:
        out.append({"type": "truncated", "loc": [], "msg": f"{len(errors) - limit} more errors"})
    return out


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or get_settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        db = await anyio.to_thread.run_sync(prepare, settings)
        runtime = ModelRuntime(settings, db)
        app.state.db, app.state.runtime = db, runtime
        # load + warm up off the event loop; /healthz answers meanwhile, /readyz says 503
        loading = asyncio.create_task(anyio.to_thread.run_sync(runtime.startup))
        yield
        runtime.stop()
        if not loading.done():
            await loading
        db.dispose()

    app = FastAPI(
        title="SAMIL service",
        version=VERSION,
        summary="Safe Artificial Machine Intelligence through Localization: values, alignment"
        " scores, plans, sessions and hosted jobs for a SAMIL agent on SafetyPointGoal1-v0.",
        lifespan=lifespan,
    )
    app.dependency_overrides[get_settings] = lambda: settings

    @app.exception_handler(ServiceError)
    async def service_error(_: Request, exc: ServiceError) -> JSONResponse:
        return JSONResponse({"detail": exc.detail}, status_code=exc.status_code)

    async def database_unavailable(_: Request, exc: Exception) -> JSONResponse:
        """The database is down, restarting or out of connections: 503, the client retries."""
        return JSONResponse(
            {"detail": f"the database is unavailable, retry: {type(exc).__name__}"},
            status_code=503,
            headers={"Retry-After": "1"},
        )

    for unavailable in (sa_exc.OperationalError, sa_exc.InterfaceError, sa_exc.TimeoutError):
        app.add_exception_handler(unavailable, database_unavailable)

    @app.exception_handler(RequestValidationError)
    async def invalid_request(_: Request, exc: RequestValidationError) -> JSONResponse:
        return JSONResponse({"detail": clean_errors(exc.errors())}, status_code=422)

    for r in (health, values, scoring, sessions, jobs, models):
        app.include_router(r.router)
    default_openapi = app.openapi

    def openapi() -> dict[str, Any]:
        """Add the body models of routes that parse their body themselves (``/v1/score``)."""
        if app.openapi_schema:
            return app.openapi_schema
        schema = default_openapi()
        comps = schema.setdefault("components", {}).setdefault("schemas", {})
        for model in (ScoreRequest,):
            js = model.model_json_schema(ref_template="#/components/schemas/{model}")
            for name, sub in js.pop("$defs", {}).items():
                comps.setdefault(name, sub)
            comps.setdefault(model.__name__, js)
        app.openapi_schema = schema
        return schema

    app.openapi = openapi
    app.add_middleware(BodySizeLimit, max_bytes=settings.max_body_bytes)
    logging.getLogger("samil").setLevel(logging.INFO)
    return app


def __getattr__(name: str) -> FastAPI:  # `uvicorn app.main:app` builds the app on first use
    if name == "app":
        globals()["app"] = create_app()
        return globals()["app"]
    raise AttributeError(name)
