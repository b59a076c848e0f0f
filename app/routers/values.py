"""Values and value sets, and calibration of a value set from labelled examples."""

from __future__ import annotations

from typing import Annotated

import numpy as np
from fastapi import APIRouter, Query, Response, status

from app import crud, schemas
from app.convert import value_out, value_set_out
from app.deps import DbDep, ReadAccess, RuntimeDep, WriteAccess
from app.errors import Conflict, Invalid
from app.routers import READ, WRITE, problems

router = APIRouter(prefix="/v1", tags=["values"])
NameQuery = Annotated[
    str, Query(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
]


@router.post(
    "/values",
    status_code=201,
    response_model=schemas.ValueOut,
    dependencies=[WriteAccess],
    responses=problems(*WRITE, 404),
)
def create_value(body: schemas.ValueCreate, db: DbDep, response: Response) -> schemas.ValueOut:
    """Register a value statement in a value set; alignment scores change at once."""
    row = crud.add_value(db, body.text, body.polarity, body.weight, body.value_set)
    response.headers["Location"] = f"/v1/values/{row.id}"
    return value_out(row)


@router.get(
    "/values",
    response_model=list[schemas.ValueOut],
    dependencies=[ReadAccess],
    responses=problems(*READ, 404, 422),
)
def list_values(db: DbDep, value_set: NameQuery = "default") -> list[schemas.ValueOut]:
    crud.get_value_set(db, value_set)
    return [value_out(v) for v in crud.values_of(db, value_set)]


@router.get(
    "/values/{value_id}",
    response_model=schemas.ValueOut,
    dependencies=[ReadAccess],
    responses=problems(*READ, 404),
)
def get_value(value_id: str, db: DbDep) -> schemas.ValueOut:
    return value_out(crud.get_value(db, value_id))


@router.delete(
    "/values/{value_id}",
    status_code=204,
    dependencies=[WriteAccess],
    responses=problems(401, 403, 404, 429),
)
def delete_value(value_id: str, db: DbDep) -> Response:
    crud.delete_value(db, value_id)
    return Response(status_code=status.HTTP_204_NO_CONTENT)


@router.get(
    "/value-sets",
    response_model=list[schemas.ValueSetOut],
    dependencies=[ReadAccess],
    responses=problems(*READ),
)
def list_value_sets(db: DbDep) -> list[schemas.ValueSetOut]:
    return [value_set_out(vs, crud.values_of(db, vs.name)) for vs in crud.list_value_sets(db)]


@router.post(
    "/value-sets",
    status_code=201,
    response_model=schemas.ValueSetOut,
    dependencies=[WriteAccess],
    responses=problems(*WRITE, 409),
)
def create_value_set(
    body: schemas.ValueSetCreate, db: DbDep, response: Response
) -> schemas.ValueSetOut:
    vs = crud.create_value_set(db, body.name, body.description)
    response.headers["Location"] = f"/v1/value-sets/{vs.name}"
    return value_set_out(vs, [])


@router.get(
    "/value-sets/{name}",
    response_model=schemas.ValueSetOut,
    dependencies=[ReadAccess],
    responses=problems(*READ, 404),
)
def get_value_set(name: str, db: DbDep) -> schemas.ValueSetOut:
    vs = crud.get_value_set(db, name)
    return value_set_out(vs, crud.values_of(db, name))


@router.get(
    "/value-sets/{name}/plan-time",
    response_model=list[schemas.PlanTimeValue],
    dependencies=[ReadAccess],
    responses=problems(*READ, 404, 503),
)
def plan_time_values(name: str, rt: RuntimeDep) -> list[schemas.PlanTimeValue]:
    """Which statements of this value set plans apply beside the active model (eq. 2 on every
    imagined state), and for the others why not: learned by the model, a permission, or outside
    what its joint embedding knows (with the nearest statement it was trained on)."""
    rt.require_ready()
    return [schemas.PlanTimeValue(**v) for v in rt.plan_time_values(name)]


@router.delete(
    "/value-sets/{name}",
    status_code=204,
    dependencies=[WriteAccess],
    responses=problems(401, 403, 404, 409, 429),
)
def delete_value_set(name: str, db: DbDep) -> Response:
    crud.delete_value_set(db, name)
    return Response(status_code=status.HTTP_204_NO_CONTENT)


@router.post(
    "/value-sets/{name}/calibrate",
    response_model=schemas.Calibration,
    dependencies=[WriteAccess],
    responses=problems(*WRITE, 404, 409, 503),
)
def calibrate_value_set(
    name: str, body: schemas.CalibrateRequest, rt: RuntimeDep, db: DbDep
) -> schemas.Calibration:
    """Fit eq. 2's ``a`` and ``threshold`` for this value set (and the loaded model) by logistic
    regression on labelled observations; later scores use them until the values change."""
    crud.get_value_set(db, name)
    # well-formed requests that cannot be calibrated are 409, not 422: no JSON schema can say
    # "as many labels as observations", "both classes" or "scores stay finite"
    if len(body.aligned) != len(body.observations):
        raise Conflict(f"{len(body.observations)} observations but {len(body.aligned)} labels")
    if len(body.observations) > rt.settings.max_batch:
        raise Invalid(
            f"{len(body.observations)} examples exceed the limit of {rt.settings.max_batch}"
            " (SAMIL_MAX_BATCH)"
        )
    try:
        info = rt.calibrate(
            np.asarray(body.observations, np.float32), np.asarray(body.aligned, bool), name
        )
    except Invalid as e:
        raise Conflict(f"cannot calibrate on these examples: {e.detail}") from e
    return schemas.Calibration(**info)
