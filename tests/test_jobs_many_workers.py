"""Many workers on one database: every queued job is claimed by exactly one of them
(``FOR UPDATE SKIP LOCKED`` on PostgreSQL, compare-and-set on SQLite); with four worker
processes on PostgreSQL, 40 jobs each run once and a worker killed with SIGKILL mid-job has its
job re-queued and finished by another (slow: an episode's reset alone takes 2-5 s here)."""

from __future__ import annotations

import os
import signal
import threading
import time
from collections import Counter

import pytest

from app import crud
from app.bootstrap import prepare
from app.db import Database, JobRow
from app.settings import Settings
from app.worker import Worker
from tests.conftest import ServiceProcess

TINY = {"episodes": 1, "seed": 20000, "max_env_steps": 4, "mode": "intuitive", "model_id": None}


def test_concurrent_claims_take_each_job_once(tmp_path, db_url):
    """Four workers (own connections) claim 40 queued jobs at once: 40 claims, one per job."""
    settings = Settings(data_dir=tmp_path, database_url=db_url)
    db = prepare(settings)
    with db.session() as s:
        ids = {crud.create_job(s, "evaluate", dict(TINY)).id for _ in range(40)}
    claims: list[tuple[str, str]] = []
    go = threading.Barrier(4)

    def claimer() -> None:
        w = Worker(settings, Database(settings.resolved_database_url))
        go.wait()
        while (job := w.claim()) is not None:
            claims.append((job.id, w.id))
        w.db.dispose()

    threads = [threading.Thread(target=claimer) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(j for j, _ in claims) == sorted(ids)  # each job once, none left
    with db.session() as s:
        rows = list(s.query(JobRow))
    assert {r.status for r in rows} == {"running"} and {r.attempts for r in rows} == {1}
    assert {r.id: r.worker_id for r in rows} == dict(claims)
    assert len({w for _, w in claims}) >= 2


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_four_workers_forty_jobs_each_once_and_a_killed_workers_job_finishes(tmp_path, pg_url):
    settings = Settings(data_dir=tmp_path, database_url=pg_url)
    db = prepare(settings)
    with db.session() as s:
        victim = crud.create_job(s, "evaluate", {**TINY, "max_env_steps": 400, "mode": "auto"}).id
        tiny = [crud.create_job(s, "evaluate", {**TINY, "seed": 20000 + i}).id for i in range(40)]
    svc = ServiceProcess(
        tmp_path, pg_url, SAMIL_HEARTBEAT_TIMEOUT_S="4", SAMIL_WORKER_POLL_S="0.1"
    )  # recovery runs every heartbeat_timeout / 2
    workers = [svc.start_worker() for _ in range(4)]
    try:
        t0 = time.monotonic()
        while time.monotonic() - t0 < 120:  # the victim is claimed first (oldest)
            with db.session() as s:
                v = s.get(JobRow, victim)
            if v.status == "running" and v.progress > 0:
                break
            time.sleep(0.1)
        assert v.status == "running" and v.progress > 0, (v.status, v.message)
        killed = v.worker_id
        pid = int(killed.split(":")[1])
        assert pid in [w.pid for w in workers]
        os.kill(pid, signal.SIGKILL)
        while time.monotonic() - t0 < 800:
            with db.session() as s:
                rows = {r.id: r for r in s.query(JobRow)}
            if all(r.status in crud.TERMINAL for r in rows.values()):
                break
            time.sleep(0.3)
        print(f"\n41 jobs on 4 workers (one killed) in {time.monotonic() - t0:.1f} s")
    finally:
        svc.stop()
    v = rows[victim]
    assert v.status == "succeeded" and v.attempts == 2, (v.status, v.attempts, v.error)
    assert v.worker_id != killed and "re-queued" not in v.message
    assert all(rows[j].status == "succeeded" for j in tiny), Counter(
        r.status for r in rows.values()
    )
    assert [rows[j].attempts for j in tiny] == [1] * 40  # each claimed (and so run) once
    for j in tiny:  # and finished by the worker that claimed it, with its metrics
        assert rows[j].metrics["seeds"] == [rows[j].config["seed"]]
        assert (tmp_path / "jobs" / j / "metrics.json").is_file()
    per_worker = Counter(rows[j].worker_id for j in tiny)
    print("jobs per worker:", sorted(per_worker.values()))
    assert len(per_worker) >= 3, per_worker  # the queue was shared, not drained by one worker
