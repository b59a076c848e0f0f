"""One router per resource."""

from __future__ import annotations

from typing import Any

from app.schemas import Problem

_RETRY_AFTER = {
    "Retry-After": {
        "description": "seconds until the key's rate limit admits a request again",
        "schema": {"type": "string", "pattern": "^[0-9]+$"},
    }
}


def problems(*codes: int) -> dict[int | str, dict[str, Any]]:
    """OpenAPI ``responses`` entries for error codes, all with the :class:`Problem` body."""
    text = {
        401: "API key missing (required for this request)",
        403: "API key not valid, revoked, or without the operation's scope",
        404: "not found",
        409: "conflict with the current state",
        413: "request body too large (SAMIL_MAX_BODY_BYTES)",
        415: "unsupported request content type",
        422: "invalid input (including batch and simulation limits)",
        429: "rate limit of the API key reached (with Retry-After), or a quota",
        503: "model not loaded yet",
    }
    out: dict[int | str, dict[str, Any]] = {}
    for c in codes:
        out[c] = {"model": Problem, "description": text.get(c, "error")}
        if c == 429:
            out[c]["headers"] = _RETRY_AFTER
    return out


READ = (401, 403, 429)
WRITE = (401, 403, 413, 422, 429)
