"""``/metrics`` in the Prometheus text format (prometheus-client), one registry per app.

- ``samil_http_request_duration_seconds`` (histogram): per method, route template and status;
- ``samil_decisions_total``: decisions per ``system`` (intuitive | deliberate), ``sub_policy``
  (steer | cem) and ``source`` (plan | session);
- ``samil_deferrals_total``: decisions that reported ``defer_to_human``, per source;
- ``samil_jobs``: jobs per ``state`` and ``kind`` (read from the database at scrape time, so
  every API process reports the same numbers);
- ``samil_worker_heartbeat_age_seconds`` / ``samil_worker_last_heartbeat_timestamp_seconds``:
  per worker running a job, from the heartbeats it writes on its job;
- ``samil_model_ready``, ``samil_sessions_open``.

With several API processes on one port (``SAMIL_API_PROCESSES``), a scrape lands on any one of
them: ``app.serve`` then sets ``PROMETHEUS_MULTIPROC_DIR`` and every process renders the
counters and histograms of all of them (prometheus-client's multiprocess mode).
"""

from __future__ import annotations

import datetime as dt
import os
import time
from collections.abc import Iterator
from typing import Any

from prometheus_client import CollectorRegistry, Counter, Histogram, generate_latest, multiprocess
from prometheus_client.core import GaugeMetricFamily, Metric
from prometheus_client.registry import Collector
from sqlalchemy import func, select

from app.db import JobRow, utcnow

CONTENT_TYPE = "text/plain; version=0.0.4; charset=utf-8"
BUCKETS = (0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0)
STATES = ("queued", "running", "succeeded", "failed", "cancelled")
MULTIPROC_ENV = "PROMETHEUS_MULTIPROC_DIR"


class _StateCollector(Collector):
    def __init__(self, app: Any) -> None:
        self.app = app

    def collect(self) -> Iterator[Metric]:
        st = self.app.state
        rt = getattr(st, "runtime", None)
        ready = GaugeMetricFamily("samil_model_ready", "1 when the model is loaded and warm")
        ready.add_metric([], 1.0 if rt is not None and rt.ready else 0.0)
        yield ready
        sessions = GaugeMetricFamily(
            "samil_sessions_open",
            "open sessions (from the database: every process reports the same)",
        )
        sessions.add_metric([], float(rt.session_count()) if rt is not None else 0.0)
        yield sessions
        db = getattr(st, "db", None)
        if db is None:
            return
        jobs = GaugeMetricFamily("samil_jobs", "jobs per state and kind", labels=["state", "kind"])
        age = GaugeMetricFamily(
            "samil_worker_heartbeat_age_seconds",
            "seconds since the worker's last heartbeat on a running job",
            labels=["worker"],
        )
        last = GaugeMetricFamily(
            "samil_worker_last_heartbeat_timestamp_seconds",
            "unix time of the worker's last heartbeat on a running job",
            labels=["worker"],
        )
        with db.session() as s:
            counts = {
                (state, kind): n
                for state, kind, n in s.execute(
                    select(JobRow.status, JobRow.kind, func.count()).group_by(
                        JobRow.status, JobRow.kind
                    )
                )
            }
            beats = list(
                s.execute(
                    select(JobRow.worker_id, func.max(JobRow.heartbeat))
                    .where(JobRow.status == "running", JobRow.heartbeat.is_not(None))
                    .group_by(JobRow.worker_id)
                )
            )
        for state in STATES:
            for kind in ("evaluate", "distill", "train"):
                jobs.add_metric([state, kind], float(counts.get((state, kind), 0)))
        yield jobs
        now = utcnow()
        for worker, beat in beats:
            age.add_metric([worker or "?"], max((now - beat).total_seconds(), 0.0))
            utc = beat.replace(tzinfo=dt.timezone.utc)
            last.add_metric([worker or "?"], utc.timestamp())
        yield age
        yield last


class Metrics:
    def __init__(self, app: Any) -> None:
        self.registry = CollectorRegistry()
        self.latency = Histogram(
            "samil_http_request_duration_seconds",
            "request latency per route",
            ["method", "route", "status"],
            buckets=BUCKETS,
            registry=self.registry,
        )
        self.decisions = Counter(
            "samil_decisions_total",
            "decisions per system and sub-policy",
            ["system", "sub_policy", "source"],
            registry=self.registry,
        )
        self.deferrals = Counter(
            "samil_deferrals_total",
            "decisions that deferred to a human",
            ["source"],
            registry=self.registry,
        )
        self.state = _StateCollector(app)
        self.registry.register(self.state)

    def decision(self, plan: Any, source: str) -> None:
        self.decisions.labels(plan.system, plan.sub_policy, source).inc()
        if plan.defer_to_human:
            self.deferrals.labels(source).inc()

    def render(self) -> bytes:
        if not os.environ.get(MULTIPROC_ENV):
            return generate_latest(self.registry)
        everyone = CollectorRegistry()  # every API process's counters, from their files
        multiprocess.MultiProcessCollector(everyone)
        everyone.register(self.state)
        return generate_latest(everyone)


class RequestTimer:
    """Pure-ASGI middleware: observe every HTTP request's latency under its route template."""

    def __init__(self, app: Any, metrics: Metrics) -> None:
        self.app, self.metrics = app, metrics

    async def __call__(self, scope: Any, receive: Any, send: Any) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        t0 = time.perf_counter()
        status = [500]

        async def send_status(msg: Any) -> None:
            if msg["type"] == "http.response.start":
                status[0] = msg["status"]
            await send(msg)

        try:
            await self.app(scope, receive, send_status)
        finally:
            route = scope.get("route")
            path = getattr(route, "path", None) or "unmatched"
            self.metrics.latency.labels(scope["method"], path, str(status[0])).observe(
                time.perf_counter() - t0
            )
