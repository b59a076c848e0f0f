"""One router per resource."""

from __future__ import annotations

from typing import Any

from app.schemas import Problem


def problems(*codes: int) -> dict[int | str, dict[str, Any]]:
    """OpenAPI ``responses`` entries for error codes, all with the :class:`Problem` body."""
    text = {
        400: "bad request",
        401: "API key missing",
        403: "API key not valid",
        404: "not found",
        409: "conflict with the current state",
        413: "request body or batch too large",
        422: "invalid input",
        429: "too many open sessions",
        503: "model not loaded yet",
    }
    return {c: {"model": Problem, "description": text.get(c, "error")} for c in codes}


WRITE = (401, 403, 413, 422)
