"""Load benchmark: remote agents stepping sessions against 1 and 2 API processes on PostgreSQL,
through a SIGKILL of one API process and a database restart; then an evaluate job on Ray.

Everything runs on 127.0.0.1: a PostgreSQL 15 cluster this script starts (``tests/pg.py``), API
processes (``uvicorn app.main:app``, bundled model, one torch thread each) on their own ports,
and ``--agents`` agent threads in this process, each with its own keep-alive connection. An
agent opens a session, sends ``--steps`` observations to ``POST /v1/sessions/{id}/act`` (mode
auto, default planner; synthetic observations, so no simulator runs on the client side),
deletes it and opens the next. Failover is client-side: agent i prefers port i mod N and, on a
connection error or a 503, retries the same request on the next port after 50 ms.

Phases (``--phase-s`` each): ``1 process`` and ``2 processes`` (steady), ``SIGKILL`` (two
processes, one killed with SIGKILL a third of the way in; the agents carry on through the
other), ``database restart`` (two processes, PostgreSQL stopped (fast) and started again a third
of the way in). Per phase: decisions/s, p50/p99 latency of answered acts, errors (non-2xx
answers and transport errors, every try counted), decisions lost (a step number that skips:
the server took a decision whose answer the agent never got), retries answered from the stored
step (each act carries ``step``, so a retry of a decision already taken gets its answer
again), sessions lost (404 on a live session), and the CPU seconds the API processes used per
wall second.

Ray: ``--ray-episodes`` evaluate episodes as one job in this process without and with
``SAMIL_RAY_ADDRESS=local`` (2 CPUs); metrics compared, wall-time ratio reported.

Usage: python benchmarks/load.py [--phase-s 60] [--agents 16] [--ray-max-env-steps 1000]
Writes benchmarks/results/load.{json,md}.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx
import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
os.environ.setdefault("HF_HUB_OFFLINE", "1")

from samil_core.provenance import provenance  # noqa: E402
from tests.conftest import ServiceProcess  # noqa: E402
from tests.pg import PostgresCluster  # noqa: E402

OUT = REPO / "benchmarks" / "results"


def cpu_seconds(pid: int) -> float:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError):
        return 0.0


class Agent(threading.Thread):
    def __init__(self, i: int, urls: list[str], stop: threading.Event, steps: int) -> None:
        super().__init__(daemon=True)
        self.i, self.urls, self.stop, self.steps = i, urls, stop, steps
        self.pref = i % len(urls)
        self.rng = np.random.default_rng(i)
        self.lat: list[float] = []
        self.errors: dict[str, int] = {}
        self.lost_decisions = self.lost_sessions = self.sessions = self.replayed = 0
        self.clients = [httpx.Client(base_url=u, timeout=30) for u in urls]

    def call(self, method: str, path: str, **kw) -> httpx.Response | None:
        """The request on the preferred process, else the next one; None once stopped."""
        k = self.pref
        while not self.stop.is_set():
            try:
                t0 = time.perf_counter()
                r = self.clients[k].request(method, path, **kw)
                if r.status_code < 500:
                    if r.status_code < 300 and path.endswith("/act"):
                        self.lat.append(time.perf_counter() - t0)
                    if r.status_code >= 400:
                        self.errors[str(r.status_code)] = self.errors.get(str(r.status_code), 0) + 1
                    return r
                self.errors[str(r.status_code)] = self.errors.get(str(r.status_code), 0) + 1
            except httpx.TransportError as e:
                self.errors[type(e).__name__] = self.errors.get(type(e).__name__, 0) + 1
            k = (k + 1) % len(self.clients)
            time.sleep(0.05)
        return None

    def run(self) -> None:
        seed = self.i * 100_000
        while not self.stop.is_set():
            r = self.call("POST", "/v1/sessions", json={"seed": seed})
            if r is None or r.status_code != 201:
                continue
            sid, done = r.json()["id"], 0
            self.sessions += 1
            seed += 1
            while done < self.steps and not self.stop.is_set():
                obs = self.rng.uniform(0, 1, 60).round(4).tolist()
                body = {"observation": obs, "step": done}  # a retry is answered, not re-planned
                r = self.call("POST", f"/v1/sessions/{sid}/act", json=body)
                if r is None:
                    break
                if r.status_code == 404:
                    self.lost_sessions += 1
                    break
                if r.status_code == 200:
                    answer = r.json()
                    self.replayed += bool(answer["replayed"])
                    self.lost_decisions += answer["step"] - done - 1
                    done = answer["step"]
            self.call("DELETE", f"/v1/sessions/{sid}")


def phase(name: str, urls: list[str], apis: list, args, event=None) -> dict:
    """Agents for ``args.phase_s`` seconds; ``event()`` runs a third of the way in."""
    stop = threading.Event()
    agents = [Agent(i, urls, stop, args.steps) for i in range(args.agents)]
    pids = [a.api.pid for a in apis]
    cpu0, t0 = sum(cpu_seconds(p) for p in pids), time.monotonic()
    load0 = os.getloadavg()[0]
    for a in agents:
        a.start()
    note = ""
    if event is not None:
        time.sleep(args.phase_s / 3)
        note = event()
        stop.wait(args.phase_s * 2 / 3)
    else:
        time.sleep(args.phase_s)
    cpu1 = sum(cpu_seconds(p) for p in pids)  # before stopping: a killed pid reads 0
    stop.set()
    for a in agents:
        a.join(timeout=60)
    wall = time.monotonic() - t0
    lat = np.array([x for a in agents for x in a.lat]) * 1e3
    errors: dict[str, int] = {}
    for a in agents:
        for k, v in a.errors.items():
            errors[k] = errors.get(k, 0) + v
    out = {
        "phase": name,
        "api_processes": len(urls),
        "wall_s": round(wall, 1),
        "decisions": int(len(lat)),
        "decisions_per_s": round(len(lat) / wall, 1),
        "p50_ms": round(float(np.percentile(lat, 50)), 1) if len(lat) else None,
        "p99_ms": round(float(np.percentile(lat, 99)), 1) if len(lat) else None,
        "errors": int(sum(errors.values())),
        "errors_by_kind": errors,
        "decisions_lost": int(sum(a.lost_decisions for a in agents)),
        "replayed": int(sum(a.replayed for a in agents)),
        "sessions": int(sum(a.sessions for a in agents)),
        "sessions_lost": int(sum(a.lost_sessions for a in agents)),
        "api_cpu_s_per_s": round((cpu1 - cpu0) / wall, 2) if event is None else None,
        "load_avg_1m_before": round(load0, 2),
        "note": note,
    }
    print(json.dumps(out), flush=True)
    return out


def ray_evaluate(args, data: Path) -> dict:
    """The same evaluate job in this process without and with a local Ray (2 CPUs)."""
    import torch

    from app import crud
    from app.bootstrap import prepare
    from app.settings import Settings
    from app.worker import Worker

    torch.set_num_threads(1)
    cfg = {"episodes": args.ray_episodes, "seed": None, "max_env_steps": args.ray_max_env_steps}
    cfg |= {"mode": "auto", "model_id": None}
    runs = {}
    for engine, addr in (("worker", None), ("ray", "local")):
        settings = Settings(data_dir=data / engine, ray_address=addr, ray_num_cpus=2)
        db = prepare(settings)
        worker = Worker(settings, db)
        with db.session() as s:
            job_id = crud.create_job(s, "evaluate", cfg).id
        t0 = time.monotonic()
        assert worker.run_job(worker.claim()) == "succeeded"
        with db.session() as s:
            runs[engine] = {**crud.get_job(s, job_id).metrics, "job_wall_s": time.monotonic() - t0}
    a, b = runs["worker"], runs["ray"]
    same = all(a[k] == b[k] for k in ("per_episode", "return_mean", "cost_mean", "planner"))
    return {
        "episodes": args.ray_episodes,
        "max_env_steps": args.ray_max_env_steps,
        "ray_cpus": 2,
        "one_process_wall_s": round(a["job_wall_s"], 1),
        "ray_wall_s": round(b["job_wall_s"], 1),
        "ratio": round(b["job_wall_s"] / a["job_wall_s"], 2),
        "metrics_identical": bool(same),
        "return_mean": a["return_mean"],
        "cost_mean": a["cost_mean"],
    }


def write(result: dict) -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "load.json").write_text(json.dumps(result, indent=1) + "\n")
    p = result["phases"]
    lines = [
        "# Load: remote agents stepping sessions on 1 and 2 API processes (PostgreSQL)",
        "",
        f"Written by `{result['provenance']['command']}` at {result['provenance']['commit']},"
        f" {result['provenance']['created']}. {result['setup']}",
        "",
        "| phase | API processes | decisions/s | p50 ms | p99 ms | errors | decisions lost |"
        " retries answered from the stored step | sessions lost | API CPU s/s | load avg before |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in p:
        errs = f"{r['errors']} {r['errors_by_kind']}" if r["errors"] else "0"
        lines.append(
            f"| {r['phase']} | {r['api_processes']} | {r['decisions_per_s']} | {r['p50_ms']} |"
            f" {r['p99_ms']} | {errs} | {r['decisions_lost']} | {r['replayed']} |"
            f" {r['sessions_lost']} |"
            f" {r['api_cpu_s_per_s'] if r['api_cpu_s_per_s'] is not None else '–'} |"
            f" {r['load_avg_1m_before']} |"
        )
    lines += ["", result["summary"], ""]
    for r in p:
        if r["note"]:
            lines.append(f"- {r['phase']}: {r['note']}")
    if result.get("ray"):
        r = result["ray"]
        lines += [
            "",
            "## Evaluate job on Ray",
            "",
            f"{r['episodes']} episodes of at most {r['max_env_steps']} env steps, one job:"
            f" one process {r['one_process_wall_s']} s, local Ray with {r['ray_cpus']} CPUs"
            f" {r['ray_wall_s']} s (ratio {r['ratio']}, Ray start-up included); metrics"
            f" identical: {r['metrics_identical']} (return {r['return_mean']:.3f},"
            f" cost {r['cost_mean']:.3f}).",
        ]
    (OUT / "load.md").write_text("\n".join(lines) + "\n")


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--phase-s", type=float, default=60.0)
    p.add_argument("--agents", type=int, default=16)
    p.add_argument("--steps", type=int, default=100, help="decisions per session")
    p.add_argument("--ray-episodes", type=int, default=8)
    p.add_argument("--ray-max-env-steps", type=int, default=1000, help="0: skip the Ray part")
    args = p.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="samil-load-"))
    pg = PostgresCluster().start()
    url = pg.create_database("load")
    env = {"SAMIL_TORCH_THREADS": "1", "SAMIL_MAX_SESSIONS": "1024"}
    apis = [ServiceProcess(tmp / f"api{i}", url, **env) for i in range(2)]
    phases = []
    try:
        for a in apis:
            a.start_api(timeout=300)
        urls = [a.url for a in apis]
        phases.append(phase("1 process", urls[:1], apis[:1], args))
        phases.append(phase("2 processes", urls, apis, args))

        def kill() -> str:
            os.kill(apis[0].api.pid, signal.SIGKILL)
            apis[0].api.wait()
            return f"API process on :{apis[0].port} killed with SIGKILL at {args.phase_s / 3:.0f} s"

        phases.append(phase("SIGKILL", urls, apis, args, kill))
        apis[0].start_api(timeout=300)

        def restart() -> str:
            t0 = time.monotonic()
            pg.restart(down_s=1.0)
            return f"PostgreSQL stopped (fast), started again: down {time.monotonic() - t0:.1f} s"

        phases.append(phase("database restart", urls, apis, args, restart))
    finally:
        for a in apis:
            a.stop()
        pg.remove()
    one, two = phases[0]["decisions_per_s"], phases[1]["decisions_per_s"]
    summary = (
        f"2 processes / 1 process: {two / one:.2f}x decisions/s; the API processes used"
        f" {phases[0]['api_cpu_s_per_s']} and {phases[1]['api_cpu_s_per_s']} CPU-seconds per"
        f" second on a machine with {os.cpu_count()} cores (one model lock and one torch thread"
        " per process: a process is bounded by one core, so the ratio is bounded by the cores"
        " the machine had free)."
    )
    ray = ray_evaluate(args, tmp) if args.ray_max_env_steps > 0 else None
    setup = (
        f"{args.agents} agents, {args.steps} decisions per session, {args.phase_s:.0f} s per"
        " phase, mode auto, default planner, synthetic observations; client-side failover over"
        f" the two ports; {os.cpu_count()} cores (the 1-minute load average before each phase is"
        " in the table)."
    )
    write(
        {
            "provenance": provenance(command="python benchmarks/load.py " + " ".join(argv or [])),
            "setup": setup,
            "summary": summary,
            "phases": phases,
            "ray": ray,
        }
    )
    print((OUT / "load.md").read_text())


if __name__ == "__main__":
    main(sys.argv[1:])
