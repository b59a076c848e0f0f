"""The job worker: claims queued jobs from the database and runs them with samil_core.

Run it beside the API (``python -m app.serve`` starts both) or alone: ``python -m app.worker``.

Lifecycle of a job: ``queued`` -> (claimed atomically by one of any number of workers)
``running`` -> ``succeeded`` | ``failed``
| ``cancelled``. While it runs, a heartbeat thread writes ``heartbeat`` every
``SAMIL_HEARTBEAT_S`` seconds and picks up cancel requests; progress rows are written at most
once per ``SAMIL_PROGRESS_INTERVAL_S``.

Recovery (documented contract): a job is *orphaned* when it is ``running`` but its worker is
gone — the worker process on this host no longer exists, or its heartbeat is older than
``SAMIL_HEARTBEAT_TIMEOUT_S`` (workers on other hosts). Every worker recovers orphans at start
and then periodically: an orphan is **re-queued** (progress reset, ``attempts`` kept) while
``attempts < SAMIL_JOB_MAX_ATTEMPTS`` (default 2), otherwise it is marked **failed** with the
reason. A worker stopped by SIGTERM/SIGINT re-queues its current job itself.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import secrets
import signal
import socket
import threading
import time
import traceback
from pathlib import Path
from typing import Any

from sqlalchemy import select, update
from sqlalchemy.exc import OperationalError

from app import crud
from app.bootstrap import prepare
from app.db import Database, JobRow, utcnow
from app.settings import Settings, get_settings

log = logging.getLogger("samil.worker")


class JobCancelled(Exception):
    """Raised by :meth:`JobContext.check` when a cancel was requested."""


class WorkerStopping(Exception):
    """Raised by :meth:`JobContext.check` when the worker received SIGTERM/SIGINT."""


def pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class JobContext:
    """What a job implementation sees: its config, progress, cancellation, artifacts."""

    def __init__(self, worker: Worker, job: JobRow) -> None:
        self.worker = worker
        self.settings = worker.settings
        self.db = worker.db
        self.job_id = job.id
        self.kind = job.kind
        self.config: dict[str, Any] = dict(job.config or {})
        self.dir = (self.settings.data_dir / "jobs" / job.id).resolve()
        self.dir.mkdir(parents=True, exist_ok=True)
        self.cancel_event = threading.Event()
        self.artifacts: list[dict[str, Any]] = []
        self.metrics: dict[str, Any] = {}
        self._last_progress = 0.0
        self._progress = (0.0, "")

    def check(self) -> None:
        """Raise if the job should stop (call it often; it is cheap)."""
        if self.worker.stopping.is_set():
            raise WorkerStopping
        if self.cancel_event.is_set():
            raise JobCancelled

    def progress(self, fraction: float, message: str = "", force: bool = False) -> None:
        """Record progress in [0, 1]; written at most once per ``progress_interval_s``."""
        self._progress = (min(max(float(fraction), 0.0), 1.0), message)
        now = time.monotonic()
        if force or now - self._last_progress >= self.settings.progress_interval_s:
            self._last_progress = now
            with self.db.session() as s:
                s.execute(
                    update(JobRow)
                    .where(JobRow.id == self.job_id)
                    .values(progress=self._progress[0], message=message, updated=utcnow())
                )
                s.commit()
        self.check()

    def write_artifact(self, name: str, data: bytes) -> Path:
        """Write ``data`` atomically under the job directory and list it as an artifact."""
        import hashlib

        from samil_core.checkpoint import atomic_write_bytes

        path = self.dir / name
        atomic_write_bytes(path, data)
        self.add_artifact(name, path, hashlib.sha256(data).hexdigest())
        return path

    def add_artifact(self, name: str, path: Path, sha256: str | None = None) -> None:
        size = (
            path.stat().st_size
            if path.is_file()
            else sum(p.stat().st_size for p in path.rglob("*") if p.is_file())
        )
        self.artifacts = [a for a in self.artifacts if a["name"] != name]
        self.artifacts.append({"name": name, "path": str(path), "bytes": size, "sha256": sha256})

    def register_model(self, model_id: str, path: Path) -> None:
        from dataclasses import asdict

        from samil_core.checkpoint import read_manifest

        with self.db.session() as s:
            manifest = asdict(read_manifest(path))
            crud.register_model(s, model_id, path, f"job:{self.job_id}", manifest)


class Worker:
    def __init__(self, settings: Settings, db: Database | None = None) -> None:
        self.settings = settings
        self.db = db or prepare(settings)
        self.host = socket.gethostname()
        self.id = f"{self.host}:{os.getpid()}:{secrets.token_hex(3)}"
        self.stopping = threading.Event()
        self._last_recover = 0.0

    # -- recovery ----------------------------------------------------------------------------
    def _orphaned(self, job: JobRow) -> str | None:
        """Why a running job has no live worker, or None if its worker may be alive."""
        wid = job.worker_id or ""
        parts = wid.split(":")
        if len(parts) == 3 and parts[0] == self.host:
            if wid == self.id:
                return None
            try:
                pid = int(parts[1])
            except ValueError:
                pid = -1
            if pid == os.getpid() or not pid_alive(pid):
                return f"worker {wid} is gone"
        age = crud.age_s(job.heartbeat)
        if age > self.settings.heartbeat_timeout_s:
            return f"no heartbeat from worker {wid or '?'} for {age:.0f} s"
        return None

    def recover(self) -> list[tuple[str, str]]:
        """Re-queue or fail orphaned running jobs; returns ``[(job id, new status)]``."""
        done = []
        with self.db.session() as s:
            for job in s.scalars(select(JobRow).where(JobRow.status == "running")):
                why = self._orphaned(job)
                if why is None:
                    continue
                now = utcnow()
                if job.cancel_requested:
                    vals = dict(status="cancelled", finished=now, message=f"cancelled ({why})")
                elif job.attempts < self.settings.job_max_attempts:
                    vals = dict(
                        status="queued",
                        progress=0.0,
                        worker_id=None,
                        heartbeat=None,
                        message=f"re-queued after attempt {job.attempts}: {why}",
                    )
                else:
                    vals = dict(
                        status="failed",
                        finished=now,
                        error=f"{why}; gave up after"
                        f" {job.attempts} attempt(s) (SAMIL_JOB_MAX_ATTEMPTS)",
                        message="worker lost",
                    )
                n = s.execute(
                    update(JobRow)
                    .where(
                        JobRow.id == job.id,
                        JobRow.status == "running",
                        JobRow.worker_id == job.worker_id,
                    )
                    .values(updated=now, **vals)
                ).rowcount
                if n:
                    done.append((job.id, vals["status"]))
                    log.warning("job %s: %s -> %s", job.id, why, vals["status"])
            s.commit()
        return done

    # -- claiming ----------------------------------------------------------------------------
    def claim(self) -> JobRow | None:
        """Move the oldest queued job to running for this worker. PostgreSQL hands each worker
        a different row (``FOR UPDATE SKIP LOCKED``); the update's ``status = 'queued'``
        condition (compare-and-set) makes it safe on SQLite, which has no row locks."""
        with self.db.session() as s:
            queued = (
                select(JobRow.id)
                .where(JobRow.status == "queued")
                .order_by(JobRow.created)
                .limit(5)
                .with_for_update(skip_locked=True)
            )
            for job_id in s.scalars(queued).all():
                now = utcnow()
                n = s.execute(
                    update(JobRow)
                    .where(JobRow.id == job_id, JobRow.status == "queued")
                    .values(
                        status="running",
                        worker_id=self.id,
                        started=now,
                        heartbeat=now,
                        updated=now,
                        attempts=JobRow.attempts + 1,
                        message="starting",
                        progress=0.0,
                        error=None,
                    )
                ).rowcount
                if n == 1:
                    s.commit()
                    return s.get(JobRow, job_id)
            s.commit()
        return None

    # -- running -----------------------------------------------------------------------------
    def _heartbeat(self, ctx: JobContext, stop: threading.Event) -> None:
        while not stop.wait(self.settings.heartbeat_s):
            try:
                with self.db.session() as s:
                    s.execute(
                        update(JobRow).where(JobRow.id == ctx.job_id).values(heartbeat=utcnow())
                    )
                    s.commit()
                    if s.scalar(select(JobRow.cancel_requested).where(JobRow.id == ctx.job_id)):
                        ctx.cancel_event.set()
            except Exception:  # a locked database must not kill the heartbeat
                log.exception("heartbeat failed")

    def _finish(self, job_id: str, **vals: Any) -> None:
        with self.db.session() as s:
            s.execute(
                update(JobRow)
                .where(JobRow.id == job_id, JobRow.worker_id == self.id)
                .values(updated=utcnow(), **vals)
            )
            s.commit()

    def run_job(self, job: JobRow) -> str:
        """Run one claimed job to a final (or re-queued) state; returns that status."""
        from app.jobs import RUNNERS

        ctx = JobContext(self, job)
        stop = threading.Event()
        hb = threading.Thread(target=self._heartbeat, args=(ctx, stop), daemon=True)
        hb.start()
        log.info("job %s (%s) started, attempt %d", job.id, job.kind, job.attempts)
        try:
            ctx.check()
            metrics = RUNNERS[job.kind](ctx)
            ctx.metrics.update(metrics or {})
            ctx.write_artifact(
                "metrics.json", json.dumps(ctx.metrics, indent=2, default=float).encode() + b"\n"
            )
            status, vals = "succeeded", dict(progress=1.0, message="done")
        except JobCancelled:
            status, vals = "cancelled", dict(message="cancelled while running")
        except WorkerStopping:
            status = "queued"
            vals = dict(
                progress=0.0,
                worker_id=None,
                heartbeat=None,
                started=None,
                attempts=max(job.attempts - 1, 0),
                message="re-queued: worker stopped",
            )
        except Exception as e:
            log.exception("job %s failed", job.id)
            status = "failed"
            vals = dict(error=f"{type(e).__name__}: {e}", message="failed")
            (ctx.dir / "error.txt").write_text(traceback.format_exc())
        finally:
            stop.set()
            hb.join(timeout=5)
        if status != "queued":
            vals["finished"] = utcnow()
        self._finish(job.id, status=status, metrics=ctx.metrics, artifacts=ctx.artifacts, **vals)
        log.info("job %s -> %s", job.id, status)
        return status

    def loop(self, once: bool = False, max_jobs: int | None = None) -> None:
        """Poll for jobs until stopped; ``once`` returns when the queue is empty."""
        import torch

        torch.set_num_threads(self.settings.torch_threads)
        self.recover()
        n = 0
        while not self.stopping.is_set():
            try:
                if time.monotonic() - self._last_recover > self.settings.heartbeat_timeout_s / 2:
                    self.recover()
                    self._last_recover = time.monotonic()
                job = self.claim()
            except OperationalError as e:  # the database restarts: wait for it
                log.warning("database unavailable: %s", e.__class__.__name__)
                self.stopping.wait(max(self.settings.worker_poll_s, 1.0))
                continue
            if job is None:
                if once:
                    return
                self.stopping.wait(self.settings.worker_poll_s)
                continue
            self.run_job(job)
            n += 1
            if max_jobs is not None and n >= max_jobs:
                return


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description="SAMIL job worker")
    p.add_argument("--once", action="store_true", help="exit when the queue is empty")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    worker = Worker(get_settings())

    def on_signal(signum: int, _frame: Any) -> None:
        log.info("signal %d: stopping after re-queueing the current job", signum)
        worker.stopping.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    log.info("worker %s polling %s", worker.id, worker.settings.resolved_database_url)
    worker.loop(once=args.once)


if __name__ == "__main__":
    main()
