"""The model registry: checkpoints with their manifests; activation swaps the served model."""

from __future__ import annotations

from fastapi import APIRouter

from app import crud, schemas
from app.convert import model_out
from app.deps import AdminAccess, DbDep, ReadAccess, RuntimeDep
from app.routers import READ, problems

router = APIRouter(prefix="/v1/models", tags=["models"])


@router.get(
    "", response_model=schemas.ModelList, dependencies=[ReadAccess], responses=problems(*READ)
)
def list_models(db: DbDep, rt: RuntimeDep) -> schemas.ModelList:
    return schemas.ModelList(models=[model_out(m, rt.model_id) for m in crud.list_models(db)])


@router.get(
    "/{model_id}",
    response_model=schemas.ModelOut,
    dependencies=[ReadAccess],
    responses=problems(*READ, 404),
)
def get_model(model_id: str, db: DbDep, rt: RuntimeDep) -> schemas.ModelOut:
    return model_out(crud.get_model(db, model_id), rt.model_id)


@router.post(
    "/{model_id}/activate",
    response_model=schemas.ModelOut,
    dependencies=[AdminAccess],
    responses=problems(401, 403, 404, 422, 429, 503),
)
def activate_model(model_id: str, db: DbDep, rt: RuntimeDep) -> schemas.ModelOut:
    """(``admin`` scope) Load this checkpoint, serve it from now on (sessions continue on it)
    and make it the registry's active model: every API process serves it within
    ``SAMIL_MODEL_POLL_S`` plus its load time, and it is the default for evaluate jobs and
    restarts."""
    rt.require_ready()
    crud.get_model(db, model_id)  # 404 before loading anything
    rt.activate(model_id)
    db.expire_all()
    return model_out(crud.get_model(db, model_id), rt.model_id)
