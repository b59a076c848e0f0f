"""Several API processes on one PostgreSQL database (real processes, a real server): sessions
move between processes and survive a SIGKILL with their acting state; activating a model
through one process changes what every process serves."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time

import httpx
import numpy as np
import pytest

from app import crud
from app.db import Database
from tests.conftest import REPO, ServiceProcess, obs60


@pytest.fixture(scope="module")
def two_apis(tmp_path_factory, postgres):
    """Two API processes (own ports) on one PostgreSQL database, no worker."""
    url = postgres.create_database("scale")
    root = tmp_path_factory.mktemp("scale")
    a, b = (ServiceProcess(root / n, url, SAMIL_WARMUP="false") for n in "ab")
    starts = [threading.Thread(target=p.start_api) for p in (a, b)]
    for t in starts:
        t.start()
    for t in starts:
        t.join()
    try:
        for p in (a, b):
            assert httpx.get(p.url + "/readyz", timeout=10).status_code == 200
        yield a, b, Database(url)
    finally:
        a.stop()
        b.stop()


def served(svc: ServiceProcess) -> str:
    r = httpx.post(svc.url + "/v1/plan", json={"observation": obs60(1)}, timeout=30)
    assert r.status_code == 200, r.text
    return r.json()["model_version"]


def test_activating_through_one_process_changes_every_process(two_apis):
    a, b, db = two_apis
    with db.session() as s:  # a second registered checkpoint (the bundled weights, another id)
        crud.register_model(s, "copy", REPO / "models/samil", "registered", {"name": "copy"})
    assert served(a).startswith("bundled/") and served(b).startswith("bundled/")
    t0 = time.monotonic()
    r = httpx.post(a.url + "/v1/models/copy/activate", timeout=60)
    assert r.status_code == 200 and r.json()["active"], r.text
    assert served(a).startswith("copy/")
    while not served(b).startswith("copy/"):
        assert time.monotonic() - t0 < 10, "the other process did not follow the registry"
        time.sleep(0.05)
    followed = time.monotonic() - t0
    print(f"\nprocess B served the model activated through A after {followed:.2f} s")
    models = {m["id"]: m for m in httpx.get(b.url + "/v1/models").json()["models"]}
    assert models["copy"]["active"] and models["copy"]["loaded"]
    assert httpx.post(b.url + "/v1/models/bundled/activate", timeout=60).status_code == 200
    t0 = time.monotonic()
    while not served(a).startswith("bundled/"):
        assert time.monotonic() - t0 < 10
        time.sleep(0.05)


def test_session_moves_between_processes_and_survives_sigkill(two_apis):
    """Created and stepped through A, stepped through B, A killed, stepped on through B: the
    decisions equal an in-process replay of ``SamilAgent.act`` from ``ActingMemory(seed)``."""
    from samil_core.agent import ActingMemory, SamilAgent
    from samil_core.config import PlannerConfig

    a, b, _ = two_apis
    body = {"seed": 17, "mode": "auto", "planner": {"mpc_samples": 32}}
    sids = [httpx.post(a.url + "/v1/sessions", json=body, timeout=30).json()["id"] for _ in "xy"]
    route = [a, a, b, b, "kill", b, b]  # then B steps both sessions on
    remote: dict[str, list] = {sid: [] for sid in sids}
    for i, svc in enumerate(route):
        if svc == "kill":
            os.kill(a.api.pid, signal.SIGKILL)
            a.api.wait()
            continue
        for sid in sids:
            obs = obs60(100 + i)
            r = httpx.post(
                f"{svc.url}/v1/sessions/{sid}/act", json={"observation": obs}, timeout=60
            )
            assert r.status_code == 200, r.text
            remote[sid].append((obs, r.json()))
    with pytest.raises(httpx.ConnectError):
        httpx.get(a.url + "/healthz", timeout=2)
    agent, _ = SamilAgent.load(REPO / "models/samil")
    planner = PlannerConfig(mpc_samples=32)
    for sid in sids:
        memory = ActingMemory(seed=17)
        for k, (obs, out) in enumerate(remote[sid]):
            action, plan, memory = agent.act(np.asarray(obs, np.float32), memory, planner, "auto")
            assert out["step"] == k + 1
            assert out["plan"]["actions"] == plan.actions, (sid, k)
            assert out["action"] == [float(x) for x in action], (sid, k)
        s = httpx.get(f"{b.url}/v1/sessions/{sid}", timeout=30).json()
        assert s["steps"] == len(remote[sid]) == 6


@pytest.mark.slow
def test_metrics_of_processes_sharing_a_port_add_up(tmp_path):
    """``app.serve --processes 2``: the processes share one port, so a scrape lands on either;
    each must report the decisions of both (prometheus-client's multiprocess mode)."""
    from prometheus_client.parser import text_string_to_metric_families

    svc = ServiceProcess(tmp_path, SAMIL_WARMUP="false", SAMIL_API_PROCESSES="2")
    log = open(tmp_path / "serve.log", "ab")
    proc = subprocess.Popen(
        [sys.executable, "-m", "app.serve", "--no-worker"],
        cwd=REPO,
        env=svc.env,
        stdout=log,
        stderr=subprocess.STDOUT,
    )
    try:
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline:
            try:  # ready through both processes: several fresh connections answer 200
                if all(
                    httpx.get(svc.url + "/readyz", timeout=2).status_code == 200 for _ in range(8)
                ):
                    break
            except httpx.HTTPError:
                pass
            time.sleep(0.5)
        n = 12
        for i in range(n):  # a new connection each: the kernel spreads them over the processes
            r = httpx.post(svc.url + "/v1/plan", json={"observation": obs60(i)}, timeout=60)
            assert r.status_code == 200, r.text
        writers = {f.stem.rsplit("_", 1)[-1] for f in (tmp_path / "metrics").glob("counter_*.db")}
        assert len(writers) == 2, writers  # both processes counted something
        for _ in range(6):
            text = httpx.get(svc.url + "/metrics", timeout=10).text
            fams = {f.name: f for f in text_string_to_metric_families(text)}
            plans = sum(
                s.value
                for s in fams["samil_decisions"].samples
                if s.name == "samil_decisions_total" and s.labels["source"] == "plan"
            )
            assert plans == n
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
