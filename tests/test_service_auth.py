"""API keys: required on write endpoints beyond loopback (or when forced), stored hashed."""

from __future__ import annotations

from types import SimpleNamespace

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select

from app.db import ApiKeyRow
from app.deps import auth_required
from app.main import create_app
from app.settings import Settings
from tests.conftest import database_url

KEY = "samil_test_key_0123456789"


@pytest.fixture(scope="module")
def client(tmp_path_factory, backend, request):
    d = tmp_path_factory.mktemp("auth")
    # no model needed for these routes: point at an empty model dir so start-up is instant
    s = Settings(
        data_dir=d,
        database_url=database_url(backend, request),
        auth="on",
        api_key=KEY,
        model_dir=d / "none",
        warmup=False,
    )
    with TestClient(create_app(s)) as c:
        yield c


def test_writes_need_a_key(client):
    body = {"text": "The robot is gentle.", "value_set": "default"}
    r = client.post("/v1/values", json=body)
    assert r.status_code == 401 and "X-API-Key" in r.json()["detail"]
    r = client.post("/v1/values", json=body, headers={"X-API-Key": "wrong"})
    assert r.status_code == 403 and "not valid" in r.json()["detail"]
    assert client.post("/v1/values", json=body, headers={"X-API-Key": KEY}).status_code == 201
    r = client.post("/v1/values", json=body, headers={"Authorization": f"Bearer {KEY}"})
    assert r.status_code == 201
    for path in ("/v1/jobs", "/v1/sessions", "/v1/plan", "/v1/score", "/v1/value-sets"):
        assert client.post(path, json={}).status_code == 401, path
    assert client.delete("/v1/values/x").status_code == 401
    assert client.post("/v1/models/bundled/activate").status_code == 401


def test_reads_do_not_need_a_key(client):
    assert client.get("/v1/values").status_code == 200
    assert client.get("/v1/jobs").status_code == 200
    assert client.get("/healthz").status_code == 200
    r = client.get("/readyz")  # no model: not ready, with a reason
    assert r.status_code == 503 and r.json()["detail"]


def test_keys_are_stored_hashed(client):
    with client.app.state.db.session() as s:
        rows = list(s.scalars(select(ApiKeyRow)))
    assert rows and all(KEY not in (r.key_hash + r.name) and len(r.key_hash) == 64 for r in rows)


def test_auto_mode_requires_keys_beyond_loopback():
    req = lambda host: SimpleNamespace(scope={"server": (host, 8000)})  # noqa: E731
    loop = Settings(host="127.0.0.1")
    assert not auth_required(loop, req("127.0.0.1"))
    assert not auth_required(loop, req("::1"))
    assert auth_required(loop, req("10.1.2.3"))  # served on 0.0.0.0, reached from outside
    assert auth_required(Settings(host="0.0.0.0"), req("127.0.0.1"))
    assert not auth_required(Settings(host="0.0.0.0", auth="off"), req("10.1.2.3"))
