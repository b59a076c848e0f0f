"""Wiring only: settings, database, model runtime, middleware, error handlers and routers.

Run it with ``python -m app.serve`` (API + worker) or ``uvicorn app.main:app``.
"""

from __future__ import annotations

import asyncio
import logging
import math
import re
from collections.abc import AsyncIterator, Sequence
from contextlib import asynccontextmanager
from typing import Annotated, Any

import anyio
from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.responses import HTMLResponse, JSONResponse, Response
from sqlalchemy import exc as sa_exc
from starlette.exceptions import HTTPException as StarletteHTTPException

from app import ui
from app.auth import Principal, keys_optional
from app.bootstrap import prepare
from app.contract import SchemaCache
from app.deps import ReadAccess
from app.errors import ServiceError
from app.metrics import CONTENT_TYPE, Metrics, RequestTimer
from app.middleware import BodySizeLimit
from app.routers import READ, health, jobs, models, problems, scoring, sessions, values
from app.runtime import ModelRuntime
from app.settings import Settings, get_settings
from app.wire import FastJSON

VERSION = "1.1.0"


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


def allowed_methods(schema: dict[str, Any], path: str) -> list[str]:
    """The methods the schema documents for this path (Starlette's 405 lists only those of
    the first route that matched, and none for routers included by FastAPI)."""
    methods: set[str] = set()
    for template, ops in schema["paths"].items():
        if re.fullmatch(re.sub(r"\\{[^/]+?\\}", "[^/]+", re.escape(template)), path):
            methods |= {m.upper() for m in ops}
    if "GET" in methods:
        methods.add("HEAD")
    order = ["GET", "HEAD", "POST", "PUT", "PATCH", "DELETE"]
    return sorted(methods, key=lambda m: order.index(m) if m in order else len(order))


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
        description="Auth modes, scopes, the binary wire and metrics: docs/service.md.",
        lifespan=lifespan,
        default_response_class=FastJSON,
        openapi_url=None,
        docs_url=None,
        redoc_url=None,
    )
    app.state.settings = settings
    app.state.metrics = metrics = Metrics(app)

    @app.exception_handler(ServiceError)
    async def service_error(_: Request, exc: ServiceError) -> Response:
        return FastJSON({"detail": exc.detail}, status_code=exc.status_code)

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
    async def invalid_request(_: Request, exc: RequestValidationError) -> Response:
        return FastJSON({"detail": clean_errors(exc.errors())}, status_code=422)

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, exc: StarletteHTTPException) -> Response:
        headers = dict(exc.headers or {})
        if exc.status_code == 400 and exc.detail == "There was an error parsing the body":
            # FastAPI's answer to a body that is not JSON (e.g. not UTF-8): a validation error
            err = {"type": "json_invalid", "loc": ["body"], "msg": "the body is not valid JSON"}
            return FastJSON({"detail": [err]}, status_code=422)
        if exc.status_code == 405:
            headers["Allow"] = ", ".join(allowed_methods(app.openapi(), request.url.path))
        return FastJSON({"detail": exc.detail}, status_code=exc.status_code, headers=headers)

    for r in (health, values, scoring, sessions, jobs, models):
        app.include_router(r.router)
    ui.mount(app)  # the dashboard at /ui (page shells; their data comes from /v1)

    @app.get(
        "/metrics",
        tags=["health"],
        response_class=Response,
        responses={
            200: {
                "content": {CONTENT_TYPE.split(";")[0]: {"schema": {"type": "string"}}},
                "description": "Prometheus text format",
            },
            **problems(*READ),
        },
    )
    def prometheus_metrics(_: Annotated[Principal, ReadAccess]) -> Response:
        """Request latency per route, decisions per system and sub-policy, deferrals, jobs per
        state, worker heartbeats (Prometheus text format)."""
        return Response(metrics.render(), media_type=CONTENT_TYPE)

    schemas = SchemaCache(app, settings)
    app.openapi = lambda: schemas.get(settings.auth == "off")  # type: ignore[method-assign]

    @app.get("/openapi.json", include_in_schema=False)
    def openapi_json(request: Request) -> Response:
        return FastJSON(schemas.get(keys_optional(settings, request)))

    @app.get("/docs", include_in_schema=False)
    def docs() -> HTMLResponse:
        return get_swagger_ui_html(openapi_url="/openapi.json", title=f"{app.title} - docs")

    app.add_middleware(BodySizeLimit, max_bytes=settings.max_body_bytes)
    app.add_middleware(RequestTimer, metrics=metrics)
    logging.getLogger("samil").setLevel(logging.INFO)
    return app


def __getattr__(name: str) -> FastAPI:  # `uvicorn app.main:app` builds the app on first use
    if name == "app":
        globals()["app"] = create_app()
        return globals()["app"]
    raise AttributeError(name)
