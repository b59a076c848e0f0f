"""Access control: modes, scopes per key, trusted proxies, key storage, revocation, rotation,
rate limits and job quotas (in process, no model: these routes answer before it matters)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select

from app import keys
from app.db import ApiKeyRow
from app.main import create_app
from app.settings import Settings
from tests.conftest import REPO, database_url

LOCAL = ("127.0.0.1", 50000)
REMOTE = ("10.1.2.3", 50000)
OUTSIDE = {"X-Forwarded-For": "203.0.113.9"}  # a client beyond the proxy


def make(tmp: Path, client: tuple[str, int] = LOCAL, **kw: object) -> TestClient:
    s = Settings(data_dir=tmp, model_dir=tmp / "none", warmup=False, **kw)
    return TestClient(create_app(s), base_url="http://127.0.0.1:8000", client=client)


def add_key(c: TestClient, name: str, scopes: tuple[str, ...]) -> str:
    with c.app.state.db.session() as s:
        return keys.create(s, name, scopes)[1]


@pytest.fixture(scope="module")
def auto(tmp_path_factory, backend, request):
    """auto mode on loopback, no trusted proxy; keys with each scope; SQLite and PostgreSQL."""
    d = tmp_path_factory.mktemp("auth-auto")
    with make(d, database_url=database_url(backend, request)) as c:
        c.keys = {sc: add_key(c, sc, (sc,)) for sc in ("read", "write", "admin")}
        c.keys["read,write"] = add_key(c, "rw", ("read", "write"))
        yield c


def h(key: str) -> dict[str, str]:
    return {"X-API-Key": key}


VALUE = {"text": "The robot is gentle.", "value_set": "default"}
READS = ["/v1/values", "/v1/value-sets", "/v1/jobs", "/v1/models", "/metrics"]


def test_loopback_needs_no_key_but_an_invalid_key_is_refused(auto):
    assert auto.get("/v1/jobs").status_code == 200
    assert auto.post("/v1/values", json=VALUE).status_code == 201
    for path in READS:
        assert auto.get(path, headers=h("samil_wrong")).status_code == 403, path
    r = auto.post("/v1/values", json=VALUE, headers={"Authorization": "Bearer samil_wrong"})
    assert r.status_code == 403 and "not valid" in r.json()["detail"]


def test_each_scope_beyond_loopback(auto):
    """Through a proxy that is not trusted, the request is not local: keys and scopes apply."""
    k = auto.keys
    for path in READS + ["/v1/jobs/x/artifacts/metrics.json", "/v1/models/bundled"]:
        r = auto.get(path, headers=OUTSIDE)
        assert r.status_code == 401 and "X-API-Key" in r.json()["detail"], path
        assert auto.get(path, headers={**OUTSIDE, **h(k["write"])}).status_code == 403, path
        assert auto.get(path, headers={**OUTSIDE, **h(k["read"])}).status_code in (200, 404)
        assert auto.get(path, headers={**OUTSIDE, **h(k["admin"])}).status_code in (200, 404)
    assert auto.post("/v1/values", json=VALUE, headers=OUTSIDE).status_code == 401
    r = auto.post("/v1/values", json=VALUE, headers={**OUTSIDE, **h(k["read"])})
    assert r.status_code == 403 and "lacks the 'write' scope" in r.json()["detail"]
    assert (
        auto.post("/v1/values", json=VALUE, headers={**OUTSIDE, **h(k["write"])}).status_code == 201
    )
    # admin only: model activation (the write key is refused, admin passes auth -> 404)
    act = "/v1/models/nope/activate"
    assert auto.post(act, headers={**OUTSIDE, **h(k["read,write"])}).status_code == 403
    assert auto.post(act, headers={**OUTSIDE, **h(k["admin"])}).status_code in (404, 503)
    # the public probes stay public
    assert auto.get("/healthz", headers=OUTSIDE).status_code == 200


def test_a_non_loopback_peer_needs_keys(tmp_path):
    with make(tmp_path, client=REMOTE) as c:
        assert c.get("/v1/jobs").status_code == 401
        assert c.get("/v1/jobs", headers=h(add_key(c, "r", ("read",)))).status_code == 200


def test_behind_a_trusted_proxy(tmp_path):
    with make(tmp_path, trusted_proxies="127.0.0.1, 10.9.0.0/16") as c:
        # the proxy forwards an outside client: keys required
        assert c.get("/v1/jobs", headers=OUTSIDE).status_code == 401
        assert (
            c.get("/v1/jobs", headers={"X-Forwarded-For": "203.0.113.9, 10.9.1.1"}).status_code
            == 401
        )
        key = add_key(c, "r", ("read",))
        assert c.get("/v1/jobs", headers={**OUTSIDE, **h(key)}).status_code == 200
        # the proxy forwards a local client: local
        assert c.get("/v1/jobs", headers={"X-Forwarded-For": "127.0.0.1"}).status_code == 200
    with make(tmp_path, client=REMOTE, trusted_proxies="127.0.0.1") as c:
        # an untrusted peer cannot claim to be local
        assert c.get("/v1/jobs", headers={"X-Forwarded-For": "127.0.0.1"}).status_code == 401


def test_auth_on_and_off(tmp_path):
    with make(tmp_path / "on", auth="on") as c:
        assert c.get("/v1/jobs").status_code == 401
        assert c.get("/v1/jobs", headers=h(add_key(c, "r", ("read",)))).status_code == 200
        spec = c.get("/openapi.json").json()
        assert spec["paths"]["/v1/plan"]["post"]["security"] == [
            {"ApiKey": ["write"]},
            {"Bearer": ["write"]},
        ]
    with make(tmp_path / "off", auth="off", client=REMOTE) as c:
        assert c.post("/v1/values", json=VALUE).status_code == 201
        assert c.get("/v1/jobs", headers=h("samil_wrong")).status_code == 403
        assert c.get("/openapi.json").json()["paths"]["/v1/plan"]["post"]["security"][0] == {}


def test_served_schema_follows_the_caller(auto):
    local = auto.get("/openapi.json").json()["paths"]["/v1/jobs"]["get"]["security"]
    remote = auto.get("/openapi.json", headers=OUTSIDE).json()["paths"]["/v1/jobs"]["get"]
    assert local == [{}, {"ApiKey": ["read"]}, {"Bearer": ["read"]}]
    assert remote["security"] == [{"ApiKey": ["read"]}, {"Bearer": ["read"]}]


def test_keys_are_stored_with_a_salted_slow_hash(auto):
    with auto.app.state.db.session() as s:
        rows = list(s.scalars(select(ApiKeyRow)))
    assert rows
    for r in rows:
        assert r.key_hash.startswith("s1$") and len(r.key_hash) <= 64
        assert all(k not in r.key_hash and not k.startswith(r.key_hash) for k in auto.keys.values())
    a, b = keys.hash_key("same-key"), keys.hash_key("same-key")
    assert a != b and keys.verify("same-key", a) and keys.verify("same-key", b)
    assert not keys.verify("other-key", a)
    assert keys.key_prefix("change-me") == "cha"  # a short key is not stored in clear


def test_legacy_sha256_keys_still_work_and_are_upgraded(tmp_path):
    import hashlib

    with make(tmp_path, auth="on") as c:
        legacy = "samil_legacy_key_000000000000"
        with c.app.state.db.session() as s:
            s.add(
                ApiKeyRow(
                    name="old",
                    key_hash=hashlib.sha256(legacy.encode()).hexdigest(),
                    prefix=legacy[:10],
                )
            )
            s.commit()
        assert c.get("/v1/jobs", headers=h(legacy)).status_code == 200
        with c.app.state.db.session() as s:
            assert s.scalars(select(ApiKeyRow)).one().key_hash.startswith("s1$rwa$")


def _keys_cli(data_dir: Path, *args: str) -> str:
    env = {**os.environ, "SAMIL_DATA_DIR": str(data_dir), "SAMIL_MODEL_DIR": str(data_dir / "x")}
    out = subprocess.run(
        [sys.executable, "-m", "app.keys", *args],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    return out.stdout.strip()


def test_cli_revocation_and_rotation_take_effect_at_once(tmp_path):
    key = _keys_cli(tmp_path, "create", "ci", "--scopes", "read")
    assert key.startswith("samil_")
    assert "ci  read  active" in _keys_cli(tmp_path, "list")
    with make(tmp_path, auth="on") as c:
        assert c.get("/v1/jobs", headers=h(key)).status_code == 200
        assert c.post("/v1/values", json=VALUE, headers=h(key)).status_code == 403
        new = _keys_cli(tmp_path, "rotate", keys.key_prefix(key))  # another process
        assert c.get("/v1/jobs", headers=h(key)).status_code == 403  # the very next request
        assert c.get("/v1/jobs", headers=h(new)).status_code == 200  # same scopes
        assert c.post("/v1/values", json=VALUE, headers=h(new)).status_code == 403
        _keys_cli(tmp_path, "scopes", keys.key_prefix(new), "read,write")
        assert c.post("/v1/values", json=VALUE, headers=h(new)).status_code == 201
        assert "revoked 1 key(s)" in _keys_cli(tmp_path, "revoke", keys.key_prefix(new))
        r = c.get("/v1/jobs", headers=h(new))
        assert r.status_code == 403 and "revoked" in r.json()["detail"]


def test_rate_limit_answers_429_with_retry_after(tmp_path):
    with make(tmp_path, auth="on", rate_limit_per_s=0.5, rate_limit_burst=3) as c:
        key, other = add_key(c, "a", ("read",)), add_key(c, "b", ("read",))
        codes = [c.get("/v1/jobs", headers=h(key)).status_code for _ in range(3)]
        assert codes == [200, 200, 200]
        r = c.get("/v1/jobs", headers=h(key))
        assert r.status_code == 429 and int(r.headers["Retry-After"]) >= 1
        assert "rate limit" in r.json()["detail"]
        assert c.get("/v1/jobs", headers=h(other)).status_code == 200  # per key


def test_job_quota_per_key(tmp_path):
    with make(tmp_path, auth="on", max_active_jobs_per_key=2) as c:
        key, other = add_key(c, "a", ("read", "write")), add_key(c, "b", ("write",))
        body = {"kind": "evaluate", "config": {"episodes": 1}}
        ids = [c.post("/v1/jobs", json=body, headers=h(key)).json()["id"] for _ in range(2)]
        r = c.post("/v1/jobs", json=body, headers=h(key))
        assert r.status_code == 429
        msg = r.json()["detail"]
        assert "job quota reached" in msg and "limit is 2" in msg and "cancel" in msg
        assert c.post("/v1/jobs", json=body, headers=h(other)).status_code == 202
        job = c.get(f"/v1/jobs/{ids[0]}", headers=h(key)).json()
        assert "_owner" not in job["config"] and job["owner"] is not None
        assert c.post(f"/v1/jobs/{ids[0]}/cancel", headers=h(key)).status_code == 202
        assert c.post("/v1/jobs", json=body, headers=h(key)).status_code == 202
