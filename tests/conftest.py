"""Shared fixtures: real service processes (uvicorn on 127.0.0.1, workers) on a database of
each backend: a temporary SQLite file and a real PostgreSQL server that the session starts
(``tests/pg.py``). Without PostgreSQL binaries its tests skip here and fail in CI."""

from __future__ import annotations

import atexit
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from tests import pg

REPO = Path(__file__).resolve().parent.parent
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class ServiceProcess:
    """An API process (``uvicorn app.main:app``) and/or worker processes for one data dir."""

    def __init__(self, data_dir: Path, database_url: str | None = None, **env: str) -> None:
        self.data_dir = data_dir
        self.database_url = database_url
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.env = {
            **os.environ,
            "SAMIL_DATA_DIR": str(data_dir),
            "SAMIL_HOST": "127.0.0.1",
            "SAMIL_PORT": str(self.port),
            "SAMIL_HEARTBEAT_S": "0.5",
            "SAMIL_PROGRESS_INTERVAL_S": "0.5",
            "SAMIL_WORKER_POLL_S": "0.2",
            "OMP_NUM_THREADS": "1",
            "PYTHONUNBUFFERED": "1",
            **({"SAMIL_DATABASE_URL": database_url} if database_url else {}),
            **env,
        }
        self.api: subprocess.Popen | None = None
        self.workers: list[subprocess.Popen] = []
        atexit.register(self.stop)  # also when a fixture's teardown is skipped

    def _spawn(self, args: list[str], name: str) -> subprocess.Popen:
        log = open(self.data_dir / f"{name}.log", "ab")
        return subprocess.Popen(
            [sys.executable, *args], cwd=REPO, env=self.env, stdout=log, stderr=subprocess.STDOUT
        )

    def start_api(self, timeout: float = 120.0) -> float:
        self.data_dir.mkdir(parents=True, exist_ok=True)
        t0 = time.monotonic()
        if self.api is not None and self.api.poll() is not None:
            self.api = None  # restarting after a kill
        assert self.api is None, "this ServiceProcess already runs an API process"
        self.api = self._spawn(
            [
                "-m",
                "uvicorn",
                "app.main:app",
                "--host",
                "127.0.0.1",
                "--port",
                str(self.port),
                "--log-level",
                "warning",
                "--no-proxy-headers",  # client addresses: SAMIL_TRUSTED_PROXIES (app.auth)
            ],
            "api",
        )
        while time.monotonic() - t0 < timeout:
            if self.api.poll() is not None:
                raise RuntimeError(f"API exited: {(self.data_dir / 'api.log').read_text()[-2000:]}")
            try:
                if httpx.get(self.url + "/readyz", timeout=2).status_code == 200:
                    return time.monotonic() - t0
            except httpx.HTTPError:
                pass
            time.sleep(0.25)
        raise TimeoutError("API not ready")

    def start_worker(self) -> subprocess.Popen:
        self.data_dir.mkdir(parents=True, exist_ok=True)
        w = self._spawn(["-m", "app.worker"], f"worker{len(self.workers)}")
        self.workers.append(w)
        return w

    def stop(self) -> None:
        for p in [*self.workers, self.api]:
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in [*self.workers, self.api]:
            if p is not None:
                try:
                    p.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    p.kill()


@pytest.fixture(scope="session")
def postgres():
    """One PostgreSQL cluster for the test session (``create_database`` per test)."""
    why = pg.available()
    if why:
        if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
            pytest.fail(f"PostgreSQL tests cannot run in CI: {why}")
        pytest.skip(f"PostgreSQL not available: {why}")
    cluster = pg.PostgresCluster().start()
    try:
        yield cluster
    finally:
        cluster.remove()


_databases = iter(range(10**6))


@pytest.fixture(scope="session", params=["sqlite", "postgresql"])
def backend(request: pytest.FixtureRequest) -> str:
    return request.param


def database_url(backend: str, request: pytest.FixtureRequest) -> str | None:
    """A new, empty database of ``backend``: None = the SQLite file in the data dir."""
    if backend == "sqlite":
        return None
    return request.getfixturevalue("postgres").create_database(f"samil{next(_databases)}")


@pytest.fixture()
def db_url(backend: str, request: pytest.FixtureRequest) -> str | None:
    """A fresh database for one test, on each backend."""
    return database_url(backend, request)


@pytest.fixture()
def pg_url(postgres: pg.PostgresCluster) -> str:
    """A fresh PostgreSQL database (tests of what only PostgreSQL does)."""
    return postgres.create_database(f"samil{next(_databases)}")


@pytest.fixture(scope="session")
def service(tmp_path_factory: pytest.TempPathFactory, backend: str, request: pytest.FixtureRequest):
    """API + one worker on each backend, shared by the HTTP tests (small limits so the 4xx
    paths are cheap)."""
    svc = ServiceProcess(
        tmp_path_factory.mktemp(f"samil-service-{backend}"),
        database_url(backend, request),
        SAMIL_MAX_BATCH="2000",
        SAMIL_MAX_BODY_BYTES=str(4 * 1024 * 1024),
    )
    try:
        svc.ready_s = svc.start_api()
        svc.start_worker()
        yield svc
    finally:
        svc.stop()


@pytest.fixture()
def http(service: ServiceProcess):
    with httpx.Client(base_url=service.url, timeout=60) as c:
        yield c


def obs60(seed: int = 0, n: int | None = None):
    import numpy as np

    rng = np.random.default_rng(seed)
    shape = (60,) if n is None else (n, 60)
    return rng.uniform(0, 1, size=shape).round(4).tolist()


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """``@pytest.mark.postgresql_slow``: the test's PostgreSQL variant runs only with the slow
    tests; the default run keeps its SQLite one (for tests whose subject is not the database:
    the rest of the default run covers PostgreSQL)."""
    for item in items:
        callspec = getattr(item, "callspec", None)
        on_pg = callspec is not None and callspec.params.get("backend") == "postgresql"
        if on_pg and item.get_closest_marker("postgresql_slow"):
            item.add_marker(pytest.mark.slow)
