"""``Annotated`` dependencies shared by the routers (tests override ``get_settings``)."""

from __future__ import annotations

import ipaddress
from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, HTTPException, Request, Security
from fastapi.security import APIKeyHeader, HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy.orm import Session

from app import crud
from app.db import Database
from app.runtime import ModelRuntime
from app.settings import Settings, get_settings

SettingsDep = Annotated[Settings, Depends(get_settings)]


def get_database(request: Request) -> Database:
    return request.app.state.db


def get_db(db: Annotated[Database, Depends(get_database)]) -> Iterator[Session]:
    with db.session() as s:
        yield s


def get_runtime(request: Request) -> ModelRuntime:
    return request.app.state.runtime


DbDep = Annotated[Session, Depends(get_db)]
DatabaseDep = Annotated[Database, Depends(get_database)]
RuntimeDep = Annotated[ModelRuntime, Depends(get_runtime)]

_api_key_header = APIKeyHeader(
    name="X-API-Key", auto_error=False, description="required on write endpoints beyond loopback"
)
_bearer = HTTPBearer(auto_error=False, description="the same API key as a bearer token")


def _is_loopback(host: str | None) -> bool:
    if not host:
        return False
    if host in ("localhost", "testserver"):
        return True
    try:
        return ipaddress.ip_address(host.split("%")[0]).is_loopback
    except ValueError:
        return False


def auth_required(settings: Settings, request: Request) -> bool:
    """Keys are needed when configured so, or when the server listens (or this request arrived)
    beyond loopback."""
    if settings.auth == "on":
        return True
    if settings.auth == "off":
        return False
    server = request.scope.get("server")
    arrived_on = server[0] if server else None
    return settings.auth_required or (arrived_on is not None and not _is_loopback(arrived_on))


def require_api_key(
    request: Request,
    settings: SettingsDep,
    database: DatabaseDep,
    header_key: Annotated[str | None, Security(_api_key_header)] = None,
    bearer: Annotated[HTTPAuthorizationCredentials | None, Security(_bearer)] = None,
) -> None:
    """401 without a key, 403 with a wrong or revoked one (only when keys are required)."""
    if not auth_required(settings, request):
        return
    key = header_key or (bearer.credentials if bearer else None)
    if not key:
        raise HTTPException(
            401,
            "an API key is required for this endpoint when the server listens beyond loopback:"
            " send it as 'X-API-Key: <key>' or 'Authorization: Bearer <key>'"
            " (create one with: python -m app.keys create NAME)",
            headers={"WWW-Authenticate": "Bearer"},
        )
    with database.session() as s:
        if crud.check_api_key(s, key) is None:
            raise HTTPException(403, "the API key is not valid or was revoked")


WriteAccess = Depends(require_api_key)
