"""The committed OpenAPI schema is current, and Schemathesis fuzzes every endpoint of a live
server from it: no 5xx, responses match the schema (status codes, content types, bodies)."""

from __future__ import annotations

import json

import pytest
import schemathesis
from hypothesis import HealthCheck, settings
from schemathesis.checks import not_a_server_error
from schemathesis.specs.openapi.checks import (
    content_type_conformance,
    response_schema_conformance,
    status_code_conformance,
)

from app.openapi_export import DEFAULT_PATH, schema_text
from tests.conftest import ServiceProcess

schemathesis.experimental.OPEN_API_3_1.enable()  # FastAPI emits OpenAPI 3.1


def test_committed_openapi_schema_is_current():
    assert DEFAULT_PATH.read_text() == schema_text(), "run: python -m app.openapi_export"


def test_schema_covers_the_v1_contract():
    paths = json.loads(DEFAULT_PATH.read_text())["paths"]
    for p in (
        "/healthz",
        "/readyz",
        "/v1/values",
        "/v1/values/{value_id}",
        "/v1/score",
        "/v1/plan",
        "/v1/sessions",
        "/v1/sessions/{session_id}/act",
        "/v1/jobs",
        "/v1/jobs/{job_id}",
        "/v1/jobs/{job_id}/cancel",
        "/v1/jobs/{job_id}/events",
        "/v1/models",
        "/v1/models/{model_id}/activate",
        "/v1/value-sets/{name}/calibrate",
    ):
        assert p in paths, p


@pytest.fixture(scope="module")
def fuzz_schema(tmp_path_factory):
    svc = ServiceProcess(tmp_path_factory.mktemp("samil-fuzz"), SAMIL_MAX_SIMULATIONS="32")
    try:
        svc.start_api()  # no worker: fuzzed jobs just stay queued
        yield schemathesis.from_uri(f"{svc.url}/openapi.json", base_url=svc.url)
    finally:
        svc.stop()


schema = schemathesis.from_pytest_fixture("fuzz_schema")
CHECKS = (
    not_a_server_error,
    status_code_conformance,
    content_type_conformance,
    response_schema_conformance,
)


@schema.parametrize()
@settings(max_examples=12, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
def test_fuzz_every_endpoint(case):
    # auth is off on loopback (tested in test_service_auth); generated header values with
    # control characters would only exercise uvicorn's own HTTP parser (a plain-text 400)
    for h in ("X-API-Key", "Authorization"):
        (case.headers or {}).pop(h, None)
    case.call_and_validate(checks=CHECKS, timeout=60)
