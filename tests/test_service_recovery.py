"""A worker killed with SIGKILL mid-job: on restart its job is re-queued (then runs to the end)
or failed once attempts are used up; nothing else in the database is lost."""

from __future__ import annotations

import os
import signal
import time

import pytest

from app import crud
from app.bootstrap import prepare
from app.db import JobRow, utcnow
from app.settings import Settings
from app.worker import Worker
from tests.conftest import ServiceProcess


def row(db, job_id):
    with db.session() as s:
        return s.get(JobRow, job_id)


@pytest.mark.slow  # ~25 s per database
def test_sigkill_mid_job_then_restart(tmp_path, db_url):
    svc = ServiceProcess(tmp_path, db_url)
    settings = Settings(data_dir=tmp_path, database_url=db_url)
    db = prepare(settings)
    with db.session() as s:
        crud.create_value_set(s, "keep", "must survive")
        crud.add_value(s, "The robot stays near the goal.", "promote", 1.0, "keep")
        victim = crud.create_job(
            s,
            "evaluate",
            {"episodes": 1, "seed": None, "max_env_steps": 100, "mode": "auto", "model_id": None},
        ).id
        time.sleep(0.01)
        waiting = crud.create_job(
            s,
            "evaluate",
            {
                "episodes": 1,
                "seed": None,
                "max_env_steps": 8,
                "mode": "intuitive",
                "model_id": None,
            },
        ).id
    w = svc.start_worker()
    t0 = time.monotonic()
    while time.monotonic() - t0 < 120:
        j = row(db, victim)
        if j.status == "running" and j.progress > 0:
            break
        time.sleep(0.2)
    assert j.status == "running" and j.progress > 0, (j.status, j.message)
    os.kill(w.pid, signal.SIGKILL)
    w.wait()
    assert row(db, victim).status == "running"  # nobody can know yet
    svc.start_worker()  # restart: recovers at start
    t0 = time.monotonic()
    seen = set()
    while time.monotonic() - t0 < 180:
        j = row(db, victim)
        seen.add((j.status, j.attempts))
        if j.status in crud.TERMINAL and row(db, waiting).status in crud.TERMINAL:
            break
        time.sleep(0.2)
    svc.stop()
    j = row(db, victim)
    assert j.status == "succeeded" and j.attempts == 2, (j.status, j.error, seen)
    assert row(db, waiting).status == "succeeded"
    with db.session() as s:
        assert [v.text for v in crud.values_of(s, "keep")] == ["The robot stays near the goal."]
        assert crud.get_value_set(s, "default") is not None


def test_recover_requeues_then_fails_when_attempts_are_used_up(tmp_path, db_url):
    settings = Settings(
        data_dir=tmp_path, database_url=db_url, job_max_attempts=2, heartbeat_timeout_s=5
    )
    db = prepare(settings)
    worker = Worker(settings, db)
    with db.session() as s:
        dead = crud.create_job(s, "evaluate", {})
        dead.status, dead.attempts, dead.heartbeat = "running", 1, utcnow()
        dead.worker_id = f"{worker.host}:999999:abc"  # no such pid on this host
        stale = crud.create_job(s, "evaluate", {})
        stale.status, stale.attempts, stale.worker_id = "running", 2, "elsewhere:1:abc"
        stale.heartbeat = utcnow().replace(year=2000)
        alive = crud.create_job(s, "evaluate", {})
        alive.status, alive.attempts, alive.worker_id = "running", 1, "elsewhere:1:abc"
        alive.heartbeat = utcnow()
        s.commit()
        ids = dead.id, stale.id, alive.id
    out = dict(worker.recover())
    assert out == {ids[0]: "queued", ids[1]: "failed"}
    assert "re-queued" in row(db, ids[0]).message
    assert "gave up after 2" in row(db, ids[1]).error
    assert row(db, ids[2]).status == "running"
