"""Start the service: the API (uvicorn) and a worker process beside it.

``python -m app.serve`` (what ``make run`` runs) binds ``SAMIL_HOST:SAMIL_PORT``
(127.0.0.1:8000 by default) with the bundled model. ``SAMIL_API_PROCESSES=N`` (or
``--processes N``) runs N API processes on that port (uvicorn workers); they share nothing but
the database, so N > 1 wants PostgreSQL or at least a local SQLite file. ``--no-worker`` starts
the API alone,
``--worker-only`` the worker alone (``python -m app.worker`` does the same). The worker is
restarted if it dies; stopping the launcher (Ctrl-C / SIGTERM) stops both.
"""

from __future__ import annotations

import argparse
import logging
import os
import shutil
import signal
import subprocess
import threading
import time

from app.metrics import MULTIPROC_ENV
from app.orphans import guarded

log = logging.getLogger("samil.serve")


def supervise_worker(stop: threading.Event, env: dict[str, str]) -> None:
    """Keep one worker process running until ``stop``; restart it if it dies."""
    proc: subprocess.Popen | None = None
    try:
        while not stop.is_set():
            if proc is None or proc.poll() is not None:
                if proc is not None:
                    log.warning("worker exited with %s; restarting", proc.returncode)
                # SIGTERM when the launcher dies, however it dies (uvicorn re-raises SIGTERM/SIGINT
                # after its graceful shutdown, skipping ``finally``)
                proc = subprocess.Popen(guarded(["-m", "app.worker"], signal.SIGTERM), env=env)
            stop.wait(1.0)
    finally:
        if proc is not None and proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                proc.kill()


def main(argv: list[str] | None = None) -> None:
    from app.settings import get_settings

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--host", default=None, help="bind address (default SAMIL_HOST, 127.0.0.1)")
    p.add_argument("--port", type=int, default=None, help="port (default SAMIL_PORT, 8000)")
    p.add_argument(
        "--processes", type=int, default=None, help="API processes (default SAMIL_API_PROCESSES, 1)"
    )
    g = p.add_mutually_exclusive_group()
    g.add_argument("--no-worker", action="store_true", help="API only")
    g.add_argument("--worker-only", action="store_true", help="worker only")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    env = dict(os.environ)
    env.setdefault("HF_HUB_OFFLINE", "1")
    env.setdefault("TRANSFORMERS_OFFLINE", "1")
    if args.host:
        env["SAMIL_HOST"] = args.host
    if args.port is not None:
        env["SAMIL_PORT"] = str(args.port)
    if args.processes is not None:
        env["SAMIL_API_PROCESSES"] = str(args.processes)
    os.environ.update(env)
    get_settings.cache_clear()
    settings = get_settings()
    if args.worker_only:
        from app.worker import main as worker_main

        worker_main([])
        return
    import uvicorn

    stop = threading.Event()
    sup = None
    if not args.no_worker:
        sup = threading.Thread(target=supervise_worker, args=(stop, env), daemon=True)
        sup.start()
    if settings.api_processes > 1 and not os.environ.get(MULTIPROC_ENV):
        # one port, several processes: each scrape renders every process's counters
        metrics_dir = (settings.data_dir / "metrics").resolve()
        shutil.rmtree(metrics_dir, ignore_errors=True)
        metrics_dir.mkdir(parents=True)
        os.environ[MULTIPROC_ENV] = str(metrics_dir)
    if settings.auth_required:
        log.info("binding %s beyond loopback: API keys required on write endpoints", settings.host)
    try:
        uvicorn.run(
            "app.main:app",
            host=settings.host,
            port=settings.port,
            workers=settings.api_processes,
            log_level="info",
            proxy_headers=False,  # X-Forwarded-For is read by app.auth (SAMIL_TRUSTED_PROXIES)
            timeout_graceful_shutdown=5,
        )
    finally:
        stop.set()
        if sup is not None:
            sup.join(timeout=20)
        time.sleep(0)


if __name__ == "__main__":
    main()
