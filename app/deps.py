"""``Annotated`` dependencies shared by the routers."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, Request, Security
from sqlalchemy.orm import Session

from app.auth import Principal, access
from app.db import Database
from app.runtime import ModelRuntime
from app.settings import Settings, request_settings

SettingsDep = Annotated[Settings, Depends(request_settings)]


async def get_database(request: Request) -> Database:
    return request.app.state.db


def get_db(db: Annotated[Database, Depends(get_database)]) -> Iterator[Session]:
    with db.session() as s:
        yield s


async def get_runtime(request: Request) -> ModelRuntime:
    return request.app.state.runtime


DbDep = Annotated[Session, Depends(get_db)]
DatabaseDep = Annotated[Database, Depends(get_database)]
RuntimeDep = Annotated[ModelRuntime, Depends(get_runtime)]

# the scopes land in the schema's security requirements (``{"ApiKey": ["write"]}``)
ReadAccess = Security(access("read"), scopes=["read"])
WriteAccess = Security(access("write"), scopes=["write"])
AdminAccess = Security(access("admin"), scopes=["admin"])
PrincipalDep = Annotated[Principal, WriteAccess]
"""The caller of a write endpoint (job submission counts its quota by it)."""
