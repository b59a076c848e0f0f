"""The committed OpenAPI schema is current, and Schemathesis 4 (the CLI, ``--checks all``,
stateful phase on) finds no failure against a live server, in ``auto`` mode on loopback and
with ``SAMIL_AUTH=on`` and a valid key.

The default suite runs every operation with a few examples; ``-m slow`` runs the full contract
check (25 examples per operation), the command docs/service.md gives for an outside run.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from app.openapi_export import DEFAULT_PATH, schema_text
from tests.conftest import REPO, ServiceProcess

KEY = "samil_schemathesis_key_0123456789abcdef"
SCHEMATHESIS = Path(sys.executable).with_name("schemathesis")


def test_committed_openapi_schema_is_current():
    assert DEFAULT_PATH.read_text() == schema_text(), "run: python -m app.openapi_export"


def test_every_planner_setting_can_be_overridden_through_the_api():
    import dataclasses

    from app.schemas import PlannerSettings
    from samil_core.config import PlannerConfig

    assert set(PlannerSettings.model_fields) == {f.name for f in dataclasses.fields(PlannerConfig)}


def test_schema_covers_the_v1_contract():
    spec = json.loads(DEFAULT_PATH.read_text())
    paths = spec["paths"]
    for p in (
        "/healthz",
        "/readyz",
        "/metrics",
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
    # the binary wire is declared, with the limits of the default settings
    for p in ("/v1/score", "/v1/plan"):
        body = paths[p]["post"]["requestBody"]["content"]
        assert {"application/json", "application/octet-stream", "application/x-npy"} <= set(body)
    sims = spec["components"]["schemas"]["PlanRequest"]["properties"]["simulations"]["anyOf"][0]
    assert sims["maximum"] == 512
    assert (
        spec["components"]["schemas"]["ScoreRequest"]["properties"]["observations"]["maxItems"]
        == 10_000
    )
    assert paths["/v1/models/{model_id}/activate"]["post"]["security"][0] == {"ApiKey": ["admin"]}


def run_schemathesis(tmp: Path, examples: int, auth: str, timeout: float) -> None:
    env = {
        "SAMIL_MAX_SIMULATIONS": "8",
        "SAMIL_MAX_BATCH": "64",
        "SAMIL_RATE_LIMIT_PER_S": "100000",
        "SAMIL_MAX_ACTIVE_JOBS_PER_KEY": "0",
        "SAMIL_AUTH": auth,
    }
    if auth == "on":
        env["SAMIL_API_KEY"] = KEY  # an admin key
    svc = ServiceProcess(tmp, **env)
    try:
        svc.start_api()  # no worker: fuzzed jobs just stay queued
        cmd = [
            str(SCHEMATHESIS),
            "run",
            f"{svc.url}/openapi.json",
            "--checks",
            "all",
            "--phases",
            "examples,fuzzing,stateful",
            "--max-examples",
            str(examples),
            "--seed",
            "1",
            "--request-timeout",
            "5",
            "--no-color",
        ]
        if auth == "on":
            cmd += ["-H", f"X-API-Key: {KEY}"]
        run_env = {**os.environ, "SCHEMATHESIS_HOOKS": "tests.schemathesis_hooks"}
        out = subprocess.run(
            cmd, cwd=REPO, env=run_env, capture_output=True, text=True, timeout=timeout
        )
        (tmp / "schemathesis.txt").write_text(out.stdout + out.stderr)
        assert out.returncode == 0, (out.stdout + out.stderr)[-6000:]
        assert "No issues found" in out.stdout or "passed" in out.stdout
    finally:
        svc.stop()


# the default run checks the contract with keys enforced; "auto" (keys once any exists) is slow
@pytest.mark.parametrize("auth", [pytest.param("auto", marks=pytest.mark.slow), "on"])
def test_schemathesis_every_operation(tmp_path, auth):
    run_schemathesis(tmp_path, examples=3, auth=auth, timeout=240)


@pytest.mark.slow
@pytest.mark.parametrize("auth", ["auto", "on"])
def test_schemathesis_full_contract(tmp_path, auth):
    run_schemathesis(tmp_path, examples=25, auth=auth, timeout=900)
