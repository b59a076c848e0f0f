"""Service benchmark over loopback, JSON and the binary wire side by side.

Starts the API alone (``uvicorn app.main:app``, default settings, bundled model, a fresh data
dir) on 127.0.0.1, waits for ``/readyz``, then, with one client (one keep-alive httpx
connection):

- ``/v1/plan`` (mode auto, model-default simulations, one observation per request): p50 / p99
  of JSON and of float32 bodies, beside the same decision in process (``ModelRuntime.plan`` on
  the bundled model in this process, one torch thread): the wire's cost is the difference;
- ``/v1/score`` (batches of 1,000 and 10,000, cosines included): states/s for JSON,
  ``application/octet-stream`` and ``application/x-npy``, beside the batched state encoder
  and eq. 2 in process.

Targets: ``/v1/score`` >= 150,000 states/s over loopback for batches of 1,000; ``/v1/plan`` at
most 3 ms above the in-process decision at p50.

Usage: python benchmarks/service.py [--plan-requests 200] [--score-requests 20]
Writes benchmarks/results/service.{md,json}.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np

from samil_core.provenance import code_version

REPO = Path(__file__).resolve().parent.parent
OUT = REPO / "benchmarks" / "results" / "service.md"
TARGET_SCORE, TARGET_PLAN_MS = 150_000, 3.0


def start_server(port: int, data_dir: str) -> subprocess.Popen:
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "SAMIL_DATA_DIR": data_dir, "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "uvicorn", "app.main:app", "--port", str(port)]
    proc = subprocess.Popen([*cmd, "--log-level", "warning"], cwd=REPO, env=env)
    t0 = time.monotonic()
    while time.monotonic() - t0 < 180:
        try:
            if httpx.get(f"http://127.0.0.1:{port}/readyz", timeout=2).status_code == 200:
                return proc
        except httpx.HTTPError:
            pass
        time.sleep(0.25)
    proc.kill()
    raise TimeoutError("server not ready")


def observations(n: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(0, 1, size=(n, 60)).astype(np.float32)


def npy(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, a)
    return buf.getvalue()


def pct(x: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(x) * 1e3, q))


class InProcess:
    """The bundled model in this process (one torch thread), for the same decisions and scores
    timed alternately with the server's: both see the same machine load."""

    def __init__(self, data_dir: str) -> None:
        import torch

        from app.bootstrap import prepare
        from app.runtime import ModelRuntime
        from app.settings import Settings

        torch.set_num_threads(1)
        settings = Settings(data_dir=Path(data_dir))
        self.rt = ModelRuntime(settings, prepare(settings))
        self.rt.startup()

    def plan(self, obs: np.ndarray) -> float:
        t = time.perf_counter()
        self.rt.plan(obs, "default")
        return time.perf_counter() - t

    def score(self, obs: np.ndarray) -> float:
        t = time.perf_counter()
        self.rt.score(obs, "default")
        return time.perf_counter() - t


def interleaved(http: httpx.Client, path: str, bodies: dict[str, list[dict]], local) -> dict:
    """Request i of every body kind, then the same work in process, for i in turn: returns the
    latencies per kind (s) and ``inproc``."""
    for kws in bodies.values():
        http.post(path, **kws[0]).raise_for_status()  # warm
    local(0)
    lat: dict[str, list[float]] = {k: [] for k in bodies}
    lat["inproc"] = []
    for i in range(len(next(iter(bodies.values())))):
        for k, kws in bodies.items():
            t = time.perf_counter()
            http.post(path, **kws[i]).raise_for_status()
            lat[k].append(time.perf_counter() - t)
        lat["inproc"].append(local(i))
    return lat


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--port", type=int, default=8765)
    p.add_argument("--plan-requests", type=int, default=200)
    p.add_argument("--score-requests", type=int, default=20)
    args = p.parse_args()
    url = f"http://127.0.0.1:{args.port}"
    plan_obs = observations(args.plan_requests, 1)
    batches = {b: observations(b, 2) for b in (1000, 10000)}
    octet = {"content-type": "application/octet-stream"}
    res: dict = {"plan": {}, "score": {}, "load_avg_before": os.getloadavg()[0]}
    with tempfile.TemporaryDirectory() as d, tempfile.TemporaryDirectory() as d_local:
        t0 = time.monotonic()
        proc = start_server(args.port, d)
        res["ready_s"] = time.monotonic() - t0
        local = InProcess(d_local)
        try:
            with httpx.Client(base_url=url, timeout=120) as http:
                js = [{"json": {"observation": o.tolist()}} for o in plan_obs]
                bn = [{"content": o.astype("<f4").tobytes(), "headers": octet} for o in plan_obs]
                res["plan"] = interleaved(
                    http, "/v1/plan", {"json": js, "binary": bn}, lambda i: local.plan(plan_obs[i])
                )
                for b, obs in batches.items():
                    n = args.score_requests if b == 1000 else max(args.score_requests // 4, 3)
                    bodies = {
                        "json": {"json": {"observations": obs.round(5).tolist()}},
                        "octet-stream": {"content": obs.astype("<f4").tobytes(), "headers": octet},
                        "x-npy": {
                            "content": npy(obs),
                            "headers": {"content-type": "application/x-npy"},
                        },
                    }
                    res["score"][b] = interleaved(
                        http,
                        "/v1/score",
                        {k: [kw] * n for k, kw in bodies.items()},
                        lambda i, obs=obs: local.score(obs),
                    )
        finally:
            proc.terminate()
            proc.wait(timeout=20)
    write(res, args)


def write(res: dict, args: argparse.Namespace) -> None:
    cpu = platform.processor() or platform.machine()
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            cpu = line.split(":", 1)[1].strip()
            break
    cmd = (
        f"python benchmarks/service.py --plan-requests {args.plan_requests}"
        f" --score-requests {args.score_requests}"
    )
    ip50 = pct(res["plan"]["inproc"], 50)
    plan_rows, summary = [], {"plan": {}, "score": {}}
    for k in ("json", "binary"):
        lat = res["plan"][k]
        p50 = pct(lat, 50)
        summary["plan"][k] = {"p50_ms": p50, "p99_ms": pct(lat, 99), "over_inproc_ms": p50 - ip50}
        plan_rows.append(
            f"| {k} | {len(lat)} | {p50:.1f} | {pct(lat, 99):.1f} | {ip50:.1f} |"
            f" {p50 - ip50:+.1f} | {p50 / ip50:.2f} |"
        )
    score_rows = []
    for b, kinds in res["score"].items():
        inp = b / float(np.median(kinds.pop("inproc")))
        summary["score"][str(b)] = {"inproc_states_per_s": inp}
        for k, lat in kinds.items():
            sps = b / float(np.median(lat))
            summary["score"][str(b)][k] = {"p50_ms": pct(lat, 50), "states_per_s": sps}
            score_rows.append(
                f"| {b} | {k} | {len(lat)} | {pct(lat, 50):.1f} | {sps:,.0f} | {inp:,.0f} |"
                f" {sps / inp:.2f} |"
            )
    s1k = max(
        v["states_per_s"] for k, v in summary["score"]["1000"].items() if k != "inproc_states_per_s"
    )
    best_plan = min(v["over_inproc_ms"] for v in summary["plan"].values())
    verdict_score = (
        f"met ({s1k:,.0f} states/s)"
        if s1k >= TARGET_SCORE
        else f"missed by {TARGET_SCORE - s1k:,.0f} states/s ({s1k / TARGET_SCORE:.0%} of it)"
    )
    verdict_plan = (
        f"met ({best_plan:+.1f} ms)"
        if best_plan <= TARGET_PLAN_MS
        else f"missed by {best_plan - TARGET_PLAN_MS:.1f} ms ({best_plan:+.1f} ms)"
    )
    lines = [
        "# Service benchmark (loopback): JSON and the binary wire",
        "",
        f"`{cmd}` at commit {code_version()} on {cpu}, {os.cpu_count()} cores, torch threads 1, one"
        " uvicorn process, bundled model, default settings, one client. Each request is timed"
        " beside the same work in this process (one torch thread), alternately, so both see the"
        f" same load (1-minute load average before the run: {res['load_avg_before']:.2f})."
        f" `/readyz` answered 200 {res['ready_s']:.1f} s after start.",
        "",
        "## `/v1/plan` (mode auto, model-default simulations, one observation per request)",
        "",
        "| body | requests | p50 ms | p99 ms | in process p50 ms | p50 over in process | ratio |",
        "|---|---:|---:|---:|---:|---:|---:|",
        *plan_rows,
        "",
        f"Target: at most {TARGET_PLAN_MS:g} ms over the in-process decision at p50: "
        f"{verdict_plan}.",
        "",
        "## `/v1/score` (cosines included, value set `default` with 4 values)",
        "",
        "| batch | body | requests | p50 ms | states/s (p50) | in process states/s | ratio |",
        "|---:|---|---:|---:|---:|---:|---:|",
        *score_rows,
        "",
        f"Target: >= {TARGET_SCORE:,} states/s for batches of 1,000: {verdict_score}."
        " In process = `ModelRuntime.score` (batched state encoder + eq. 2) on the same arrays;"
        " responses are rendered by orjson in both wire formats.",
        "",
    ]
    OUT.write_text("\n".join(lines))
    OUT.with_suffix(".json").write_text(
        json.dumps(
            {
                "commit": code_version(),
                "command": cmd,
                "cpu": cpu,
                "load_avg_before": res["load_avg_before"],
                **summary,
            },
            indent=2,
        )
        + "\n"
    )
    print("\n".join(lines))


if __name__ == "__main__":
    main()
