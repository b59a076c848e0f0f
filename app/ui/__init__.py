"""The dashboard at ``/ui``: server-rendered page shells (Jinja2) and one small script.

Every datum on a page comes from the JSON API (``/v1``), fetched by ``static/ui.js`` with the
API key the person entered (kept in ``sessionStorage``, sent as ``Authorization: Bearer``), so
the pages are under exactly the API's auth and scopes; the shells themselves hold no data. No
build step and no CDN: the files under ``static/`` are served as they are.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from fastapi import APIRouter, FastAPI, Request
from fastapi.responses import RedirectResponse, Response
from fastapi.staticfiles import StaticFiles
from fastapi.templating import Jinja2Templates

HERE = Path(__file__).resolve().parent
STATIC = HERE / "static"
templates = Jinja2Templates(directory=str(HERE / "templates"))
NAV = (("values", "Values"), ("jobs", "Jobs"), ("models", "Models"), ("episodes", "Episodes"))

router = APIRouter(prefix="/ui", include_in_schema=False)


def _asset_version() -> str:
    h = hashlib.sha256()
    for p in sorted(STATIC.iterdir()):
        h.update(p.read_bytes())
    return h.hexdigest()[:10]


VERSION = _asset_version()


def _page(request: Request, page: str, title: str, **context: object) -> Response:
    return templates.TemplateResponse(
        request,
        f"{page}.html",
        {"page": page, "title": title, "nav": NAV, "asset_version": VERSION, **context},
    )


@router.get("")
def home() -> RedirectResponse:
    return RedirectResponse("/ui/jobs", status_code=307)


@router.get("/values")
def values_page(request: Request) -> Response:
    """Value sets and statements: add, remove, calibrate, preview a statement's scores."""
    return _page(request, "values", "Values")


@router.get("/jobs")
def jobs_page(request: Request) -> Response:
    """Submit evaluate / distill / train jobs; the list of jobs."""
    return _page(request, "jobs", "Jobs")


@router.get("/jobs/{job_id}")
def job_page(request: Request, job_id: str) -> Response:
    """One job: live progress (SSE), curves, metrics, artifacts, episodes, cancel."""
    return _page(request, "job", "Job", job_id=job_id, nav_current="jobs")


@router.get("/models")
def models_page(request: Request) -> Response:
    """The model registry: manifests, activation."""
    return _page(request, "models", "Models")


@router.get("/episodes")
def episodes_page(request: Request) -> Response:
    """Top-down replays of recorded evaluation episodes, two side by side."""
    return _page(request, "episodes", "Episodes")


def mount(app: FastAPI) -> None:
    """Add the pages and their static files to ``app``."""
    app.include_router(router)
    app.mount("/ui/static", StaticFiles(directory=str(STATIC)), name="ui-static")
