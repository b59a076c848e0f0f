"""Service benchmark over loopback: ``/v1/plan`` latency and ``/v1/score`` throughput.

Starts the API alone (``uvicorn app.main:app``, default settings, bundled model, a fresh data
dir) on 127.0.0.1, waits for ``/readyz``, then measures with 1 and 8 concurrent clients (one
thread + one keep-alive httpx connection each):

- ``/v1/plan``: default settings (mode auto, model-default simulations), one observation per
  request; p50 / p99 latency seen by the client, and requests/s.
- ``/v1/score``: batches of 1,000 and 10,000 observations, cosines included; states/s.

Usage: python benchmarks/service.py [--plan-requests 200] [--score-requests 10]
Writes benchmarks/results/service.md.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx
import numpy as np

REPO = Path(__file__).resolve().parent.parent
OUT = REPO / "benchmarks" / "results" / "service.md"


def start_server(port: int, data_dir: str) -> subprocess.Popen:
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "SAMIL_DATA_DIR": data_dir, "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "uvicorn",
            "app.main:app",
            "--port",
            str(port),
            "--log-level",
            "warning",
        ],
        cwd=REPO,
        env=env,
    )
    t0 = time.monotonic()
    while time.monotonic() - t0 < 120:
        try:
            if httpx.get(f"http://127.0.0.1:{port}/readyz", timeout=2).status_code == 200:
                return proc
        except httpx.HTTPError:
            pass
        time.sleep(0.25)
    proc.kill()
    raise TimeoutError("server not ready")


def observations(n: int, seed: int) -> list[list[float]]:
    rng = np.random.default_rng(seed)
    o = rng.uniform(0, 1, size=(n, 60)).astype(np.float32)
    return o.round(5).tolist()


def run_clients(url: str, clients: int, per_client: int, make_body, path: str):
    """Each client thread sends ``per_client`` requests; returns latencies (s) and wall time."""
    lat: list[float] = []
    lock = threading.Lock()
    bodies = [
        [json.dumps(make_body(c, i)).encode() for i in range(per_client)] for c in range(clients)
    ]
    barrier = threading.Barrier(clients + 1)

    def worker(c: int) -> None:
        with httpx.Client(
            base_url=url, timeout=120, headers={"content-type": "application/json"}
        ) as http:
            http.post(path, content=bodies[c][0]).raise_for_status()  # warm connection
            barrier.wait()
            mine = []
            for b in bodies[c]:
                t = time.perf_counter()
                r = http.post(path, content=b)
                r.raise_for_status()
                mine.append(time.perf_counter() - t)
            with lock:
                lat.extend(mine)

    threads = [threading.Thread(target=worker, args=(c,)) for c in range(clients)]
    for t in threads:
        t.start()
    barrier.wait()
    t0 = time.perf_counter()
    for t in threads:
        t.join()
    return lat, time.perf_counter() - t0


def pct(x: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(x) * 1e3, q))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--port", type=int, default=8765)
    p.add_argument("--plan-requests", type=int, default=200, help="per client count total")
    p.add_argument("--score-requests", type=int, default=10, help="per batch size and client")
    args = p.parse_args()
    url = f"http://127.0.0.1:{args.port}"
    with tempfile.TemporaryDirectory() as d:
        t0 = time.monotonic()
        proc = start_server(args.port, d)
        ready_s = time.monotonic() - t0
        try:
            rows_plan, rows_score = [], []
            for clients in (1, 8):
                per = max(args.plan_requests // clients, 5)
                obs = observations(per * clients, 1)
                lat, wall = run_clients(
                    url,
                    clients,
                    per,
                    lambda c, i, obs=obs, per=per: {"observation": obs[c * per + i]},
                    "/v1/plan",
                )
                rows_plan.append((clients, len(lat), pct(lat, 50), pct(lat, 99), len(lat) / wall))
                print(
                    f"plan  clients={clients}: p50 {pct(lat, 50):.1f} ms p99 {pct(lat, 99):.1f}"
                    f" ms, {len(lat) / wall:.1f} req/s",
                    flush=True,
                )
            for batch in (1000, 10000):
                obs = observations(batch, 2)
                for clients in (1, 8):
                    per = args.score_requests if clients == 1 else max(args.score_requests // 2, 2)
                    lat, wall = run_clients(
                        url, clients, per, lambda c, i, obs=obs: {"observations": obs}, "/v1/score"
                    )
                    sps = len(lat) * batch / wall
                    rows_score.append((batch, clients, len(lat), pct(lat, 50), sps))
                    print(
                        f"score batch={batch} clients={clients}: p50 {pct(lat, 50):.0f} ms,"
                        f" {sps:,.0f} states/s",
                        flush=True,
                    )
        finally:
            proc.terminate()
            proc.wait(timeout=20)
    write(rows_plan, rows_score, ready_s, args)


def write(rows_plan, rows_score, ready_s, args) -> None:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    lines = [
        "# Service benchmark (loopback)",
        "",
        f"`python benchmarks/service.py --plan-requests {args.plan_requests} --score-requests"
        f" {args.score_requests}` on {cpu}, {os.cpu_count()} cores,"
        f" torch threads 1, one uvicorn worker process, bundled model, default settings."
        f" `/readyz` answered 200 {ready_s:.1f} s after the server process started.",
        "",
        "## `/v1/plan` (one observation per request, mode auto, model-default simulations)",
        "",
        "| clients | requests | p50 ms | p99 ms | requests/s |",
        "|---:|---:|---:|---:|---:|",
        *[
            f"| {c} | {n} | {p50:.1f} | {p99:.1f} | {rps:.1f} |"
            for c, n, p50, p99, rps in rows_plan
        ],
        "",
        "Target: p50 <= 50 ms with one client. Requests share one torch model behind a lock, so"
        " with 8 clients latency grows with the queue while throughput stays that of one core.",
        "",
        "## `/v1/score` (cosines included, value set `default` with 4 values)",
        "",
        "| batch | clients | requests | p50 ms/request | states/s |",
        "|---:|---:|---:|---:|---:|",
        *[f"| {b} | {c} | {n} | {p50:.0f} | {sps:,.0f} |" for b, c, n, p50, sps in rows_score],
        "",
        "Target: >= 20,000 states/s. Time per request is mostly JSON parsing/validation of"
        " 60 floats per state and writing the answer; the batched state encoder itself takes"
        " ~5 ms per 1,000 states.",
        "",
    ]
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text("\n".join(lines))
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
