"""The OpenAPI schema as this server enforces it: security per operation and auth mode, the
limits of the settings, the body models of routes that parse their body themselves.

``/openapi.json`` serves the variant that applies to the asking client: with ``SAMIL_AUTH=on``
(or ``auto`` and a client beyond loopback) every ``/v1`` operation requires a key with its
scope; with ``off`` (or ``auto`` and a local client) the key is optional (``{}`` among the
security requirements), yet a key that is sent must be valid. The committed ``openapi.json``
is the first variant with the default settings.
"""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi

from app.schemas import CalibrateRequest, PlanRequest, ScoreRequest
from app.settings import Settings
from app.wire import ROW_BYTES

SELF_PARSED = (ScoreRequest, PlanRequest)  # bodies read by the route itself (binary or JSON)
AUTH_TEXT = {
    "required": "Every `/v1` operation and `/metrics` require an API key (`X-API-Key` or"
    " `Authorization: Bearer`) with the scope listed in its `security` (`read`, `write` or"
    " `admin`; `admin` implies the others); keys are rate limited (429 with `Retry-After`).",
    "optional": "This server admits this client without a key (`SAMIL_AUTH=off`, or `auto` on"
    " loopback), so `security` lists `{}`; a key that is sent must still be valid (403).",
}


def _limit_simulations(schema: dict[str, Any], maximum: int) -> None:
    """Set ``maximum`` on an ``int | None`` field's integer branch."""
    for branch in schema.get("anyOf", [schema]):
        if branch.get("type") == "integer":
            branch["maximum"] = maximum


def build(app: FastAPI, settings: Settings, optional_auth: bool) -> dict[str, Any]:
    auth_text = AUTH_TEXT["optional" if optional_auth else "required"]
    schema = get_openapi(
        title=app.title,
        version=app.version,
        summary=app.summary,
        description=f"{app.description}\n\n{auth_text}",
        routes=app.routes,
    )
    comps = schema.setdefault("components", {}).setdefault("schemas", {})
    for model in SELF_PARSED:
        js = model.model_json_schema(ref_template="#/components/schemas/{model}")
        for name, sub in js.pop("$defs", {}).items():
            comps.setdefault(name, sub)
        comps.setdefault(model.__name__, js)
    # limits served from the settings, so that the schema states what the server refuses
    sims = settings.max_simulations
    for name in ("PlanRequest", "SessionCreate", "PlannerSettings"):
        _limit_simulations(comps[name]["properties"]["simulations"], sims)
    for name in (ScoreRequest.__name__, CalibrateRequest.__name__):
        comps[name]["properties"]["observations"]["maxItems"] = settings.max_batch
    comps[CalibrateRequest.__name__]["properties"]["aligned"]["maxItems"] = settings.max_batch
    octet = "application/octet-stream"
    for path, rows in (("/v1/score", settings.max_batch), ("/v1/plan", 1)):
        body = schema["paths"][path]["post"]["requestBody"]["content"][octet]["schema"]
        body["maxLength"] = rows * ROW_BYTES
    for p in schema["paths"]["/v1/plan"]["post"]["parameters"]:
        if p["name"] == "simulations":
            _limit_simulations(p["schema"], sims)
    # security per operation as enforced: the scopes come from the routes' Security()
    for ops in schema["paths"].values():
        for op in ops.values():
            reqs = op.get("security")
            if reqs and optional_auth:
                op["security"] = [{}, *reqs]
    return schema


class SchemaCache:
    """Both variants, built once per app."""

    def __init__(self, app: FastAPI, settings: Settings) -> None:
        self.app, self.settings = app, settings
        self._built: dict[bool, dict[str, Any]] = {}

    def get(self, optional_auth: bool) -> dict[str, Any]:
        if optional_auth not in self._built:
            self._built[optional_auth] = build(self.app, self.settings, optional_auth)
        return self._built[optional_auth]
