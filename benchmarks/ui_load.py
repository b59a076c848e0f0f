"""Dashboard page loads over loopback with a 1,000-decision episode replay.

A real API process (``uvicorn app.main:app``, SQLite) serves the pages; Debian's Chromium
(headless, driven by Playwright) opens each one in a fresh browser context (nothing cached) and
the time from navigation to the page's ``data-ready`` mark (every datum fetched from the API and
drawn) is measured, ``--reps`` times per page. The episode is recorded in process by the same
path the evaluate job uses (``samil_core.evaluation.evaluate(on_episode=...)`` and
``samil_core.replay.record_episode``) with ``action_repeat=1``, so that one 1,000-step episode
is 1,000 decisions (the bundled model plans for 4 env steps per decision, so it acts worse than
in the README's rows; the load is what is measured), and it is registered as the artifact of a
finished evaluate job in the service's database. The episodes page is measured with that
replay alone and side by side with itself; stepping is timed too (one decision redrawn).

Writes benchmarks/results/ui_load.{json,md}:

    python benchmarks/ui_load.py [--reps 5] [--decisions 1000]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import re
import statistics
import sys
import tempfile
import time
from pathlib import Path

import httpx

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from samil_core.provenance import provenance  # noqa: E402
from tests import browser  # noqa: E402
from tests.conftest import ServiceProcess  # noqa: E402

OUT = REPO / "benchmarks" / "results"
TARGET_S = 1.0
DCL = "() => performance.getEntriesByType('navigation')[0].domContentLoadedEventEnd"


def record(decisions: int) -> dict:
    from samil_core.agent import SamilAgent
    from samil_core.config import PlannerConfig
    from samil_core.evaluation import evaluate
    from samil_core.replay import record_episode

    agent, _ = SamilAgent.load(REPO / "models" / "samil")
    agent.eval()
    planner = PlannerConfig()
    got = []
    evaluate(
        agent,
        seeds=[10000],
        planner=planner,
        action_repeat=1,
        max_env_steps=decisions,
        on_episode=lambda seed, ep, plans: got.append((seed, ep, plans)),
    )
    seed, ep, plans = got[0]
    rec = record_episode(agent, ep, plans, seed, unc_threshold=float(planner.unc_threshold))
    rec["action_repeat"] = 1
    return rec


def register(svc: ServiceProcess, rec: dict) -> str:
    """A finished evaluate job in the service's database whose artifact is the recording."""
    from app import crud
    from app.bootstrap import prepare
    from app.db import JobRow, utcnow
    from app.settings import Settings

    data = json.dumps(rec, separators=(",", ":")).encode()
    path = svc.data_dir / "bench-episode-10000.json"
    path.write_bytes(data)
    db = prepare(Settings(data_dir=svc.data_dir))
    row = {
        "seed": rec["seed"],
        "ret": rec["return"],
        "cost": rec["cost"],
        "goals_reached": rec["goals_reached"],
        "env_steps": rec["env_steps"],
    }
    with db.session() as s:
        job = crud.create_job(s, "evaluate", {"episodes": 1, "seed": 10000, "benchmark": True})
        job_id = job.id
        s.query(JobRow).filter(JobRow.id == job_id).update(
            {
                "status": "succeeded",
                "progress": 1.0,
                "message": "done (benchmarks/ui_load.py)",
                "metrics": {"episodes": 1, "per_episode": [row], "return_mean": row["ret"]},
                "artifacts": [
                    {
                        "name": "episode-10000.json",
                        "path": str(path),
                        "bytes": len(data),
                        "sha256": hashlib.sha256(data).hexdigest(),
                    }
                ],
                "started": utcnow(),
                "finished": utcnow(),
            }
        )
        s.commit()
    db.dispose()
    return job_id


def measure(url: str, job_id: str, reps: int) -> dict:
    from playwright.sync_api import sync_playwright

    pages = {
        "values": ("/ui/values", "body[data-ready='1']"),
        "jobs": ("/ui/jobs", "body[data-ready='1']"),
        "job": (f"/ui/jobs/{job_id}", "body[data-done]"),
        "models": ("/ui/models", "body[data-ready='1']"),
        "episodes (one 1,000-decision replay)": (
            f"/ui/episodes?job={job_id}&seed=10000",
            "body[data-ready='1'] #pane-a[data-decisions='1000']",
        ),
        "episodes (two side by side)": (
            f"/ui/episodes?job={job_id}&seed=10000&job2={job_id}&seed2=10000",
            "body[data-ready='1'] #pane-b[data-decisions='1000']",
        ),
    }
    out: dict = {}
    with sync_playwright() as p:
        b = browser.launch(p)
        for name, (path, ready) in pages.items():
            times, nav = [], []
            for _ in range(reps + 1):  # the first is a warm-up of the server's routes
                ctx = b.new_context()
                page = ctx.new_page()
                t0 = time.perf_counter()
                page.goto(url + path, wait_until="commit")
                page.wait_for_selector(ready, state="attached", timeout=30_000)
                times.append(time.perf_counter() - t0)
                nav.append(page.evaluate(DCL))
                if name.startswith("episodes (one"):
                    out["step_ms"] = page.evaluate(
                        """() => { const r = document.querySelector('#scrub-a');
                        const t0 = performance.now();
                        for (let i = 0; i < 200; i++) { r.value = String(i * 5);
                          r.dispatchEvent(new Event('input')); }
                        return (performance.now() - t0) / 200; }"""
                    )
                ctx.close()
            times, nav = times[1:], nav[1:]
            out[name] = {
                "path": re.sub(r"/jobs/[0-9a-f]+", "/jobs/{id}", path.split("?")[0]),
                "median_s": statistics.median(times),
                "max_s": max(times),
                "dom_content_loaded_ms": statistics.median(nav),
                "runs": [round(t, 4) for t in times],
            }
        b.close()
    return out


def write(res: dict, args: argparse.Namespace) -> None:
    pages = {k: v for k, v in res["pages"].items()}
    worst = max(v["max_s"] for v in pages.values())
    rows = [
        f"| {k} | `{v['path']}` | {v['median_s'] * 1000:.0f} | {v['max_s'] * 1000:.0f} |"
        f" {v['dom_content_loaded_ms']:.0f} |"
        for k, v in pages.items()
    ]
    verdict = "met" if worst < TARGET_S else "missed"
    md = [
        "# Dashboard page loads (loopback, 1,000-decision episode)",
        "",
        f"`{res['provenance']['command']}` at commit `{res['provenance']['commit']}`,"
        f" {res['provenance']['created']}. Headless Debian Chromium ({res['chromium']}) via"
        " Playwright, a fresh browser context per load (nothing cached), the API process on"
        " SQLite on the same shared 2-core machine. Time: navigation start to the page's"
        " `data-ready` mark (all its API calls answered and drawn); the job page waits for its"
        f" metrics and episodes. {args.reps} loads per page after one warm-up.",
        "",
        f"Replay: {res['decisions']} decisions, {res['replay_bytes'] / 1e6:.2f} MB of JSON"
        f" ({res['replay_bytes'] / res['decisions'] / 1000:.2f} kB per decision, observations"
        " included for the values page's score preview).",
        "",
        "| page | path | median ms | max ms | DOMContentLoaded ms |",
        "|---|---|---|---|---|",
        *rows,
        "",
        f"Target: every page under {TARGET_S:.0f} s: **{verdict}** (slowest load"
        f" {worst * 1000:.0f} ms). Redrawing one decision of the replay (scrubber input):"
        f" {res['pages_extra']['step_ms']:.2f} ms.",
        "",
    ]
    (OUT / "ui_load.md").write_text("\n".join(md))
    (OUT / "ui_load.json").write_text(json.dumps(res, indent=2) + "\n")
    print("\n".join(md))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--decisions", type=int, default=1000)
    args = ap.parse_args()
    why = browser.missing()
    if why:
        sys.exit(f"cannot run: {why}")
    t0 = time.time()
    rec = record(args.decisions)
    print(f"recorded {rec['decisions']} decisions in {time.time() - t0:.0f} s", flush=True)
    with tempfile.TemporaryDirectory(prefix="samil-ui-bench-") as tmp:
        svc = ServiceProcess(Path(tmp))
        try:
            svc.start_api()
            job_id = register(svc, rec)
            assert httpx.get(f"{svc.url}/v1/jobs/{job_id}/episodes").json()["episodes"]
            pages = measure(svc.url, job_id, args.reps)
        finally:
            svc.stop()
    extra = {"step_ms": pages.pop("step_ms")}
    import subprocess

    version = subprocess.run(
        [str(browser.CHROMIUM), "--version"], capture_output=True, text=True
    ).stdout.strip()
    res = {
        "provenance": provenance(
            f"python benchmarks/ui_load.py --reps {args.reps} --decisions {args.decisions}"
        ),
        "chromium": version,
        "decisions": rec["decisions"],
        "replay_bytes": len(json.dumps(rec, separators=(",", ":")).encode()),
        "target_s": TARGET_S,
        "pages": pages,
        "pages_extra": extra,
    }
    write(res, args)


if __name__ == "__main__":
    main()
