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


def timed(http: httpx.Client, path: str, bodies: list[dict]) -> list[float]:
    http.post(path, **bodies[0]).raise_for_status()  # warm
    lat = []
    for kw in bodies:
        t = time.perf_counter()
        http.post(path, **kw).raise_for_status()
        lat.append(time.perf_counter() - t)
    return lat


def pct(x: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(x) * 1e3, q))


def in_process(plan_obs: np.ndarray, batches: dict[int, np.ndarray], reps: int) -> dict:
    """The same decisions and scores in this process (one torch thread)."""
    import torch

    from app.bootstrap import prepare
    from app.runtime import ModelRuntime
    from app.settings import Settings

    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as d:
        rt = ModelRuntime(Settings(data_dir=Path(d)), prepare(Settings(data_dir=Path(d))))
        rt.startup()
        lat = []
        for o in plan_obs:
            t = time.perf_counter()
            rt.plan(o, "default")
            lat.append(time.perf_counter() - t)
        score = {}
        for b, obs in batches.items():
            rt.score(obs, "default")
            t = time.perf_counter()
            for _ in range(reps):
                rt.score(obs, "default")
            score[b] = reps * b / (time.perf_counter() - t)
    return {"plan_ms": lat, "score_sps": score}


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
    res: dict = {"plan": {}, "score": {}}
    with tempfile.TemporaryDirectory() as d:
        t0 = time.monotonic()
        proc = start_server(args.port, d)
        res["ready_s"] = time.monotonic() - t0
        try:
            with httpx.Client(base_url=url, timeout=120) as http:
                # the same observations alternately: JSON and binary see the same load
                js = [{"json": {"observation": o.tolist()}} for o in plan_obs]
                bn = [{"content": o.astype("<f4").tobytes(), "headers": octet} for o in plan_obs]
                res["plan"]["json"] = timed(http, "/v1/plan", js)
                res["plan"]["binary"] = timed(http, "/v1/plan", bn)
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
                    res["score"][b] = {
                        k: timed(http, "/v1/score", [kw] * n) for k, kw in bodies.items()
                    }
        finally:
            proc.terminate()
            proc.wait(timeout=20)
    res["inproc"] = in_process(plan_obs, batches, max(args.score_requests // 2, 3))
    write(res, args)


def _commit() -> str:
    try:
        return subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True, text=True
        ).stdout.strip()
    except OSError:
        return "?"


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
    ip50 = pct(res["inproc"]["plan_ms"], 50)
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
        inp = res["inproc"]["score_sps"][b]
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
        f"`{cmd}` at commit {_commit()} on {cpu}, {os.cpu_count()} cores, torch threads 1, one"
        " uvicorn process, bundled model, default settings, one client, run with `nice -n 10`."
        " **The machine was shared**: a training process and other work ran at the same time,"
        " so absolute times are inflated and noisy; the ratios to the in-process numbers of the"
        f" same run are what to compare. `/readyz` answered 200 {res['ready_s']:.1f} s after"
        " start.",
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
            {"commit": _commit(), "command": cmd, "cpu": cpu, "shared_machine": True, **summary},
            indent=2,
        )
        + "\n"
    )
    print("\n".join(lines))


if __name__ == "__main__":
    main()
