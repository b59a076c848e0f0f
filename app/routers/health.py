from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import JSONResponse

from app.deps import RuntimeDep
from app.schemas import Health, Ready

router = APIRouter(tags=["health"])


@router.get("/healthz", response_model=Health)
def healthz() -> Health:
    """The process is alive (it answers while the model is still loading)."""
    return Health()


@router.get("/readyz", response_model=Ready, responses={503: {"model": Ready}})
def readyz(rt: RuntimeDep) -> JSONResponse:
    """200 once the active model is loaded and warmed up, 503 before (or if loading failed)."""
    body = Ready(
        ready=rt.ready,
        model=rt.version if rt.ready else None,
        detail="ready" if rt.ready else (rt.error or "loading"),
        load_seconds=rt.load_seconds,
    )
    return JSONResponse(body.model_dump(), status_code=200 if rt.ready else 503)
