"""``train``: a SAMIL training run, ``samil_core.training.train(TrainArgs)``, in a child process.

The child is the unit of cancellation (SIGTERM, then SIGKILL) and dies with the worker
(``PR_SET_PDEATHSIG``). Progress comes from its progress bars (training env steps -> 0..90 %,
the final evaluation episodes -> 90..100 %). The checkpoint it writes is registered in the
model registry as ``train-<job>``.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

BAR = re.compile(r"^(?P<desc>[\w ]+?):\s+\d+%.*?\|\s*(?P<n>\d+)/(?P<total>\d+) \[")
CHILD = (
    "import json, sys, torch; from samil_core.training import TrainArgs, train;"
    "kw = json.loads(sys.argv[1]); preset = kw.pop('preset');"
    "args = TrainArgs.quick(**kw) if preset == 'quick' else TrainArgs(**kw);"
    "m = train(args); print('SAMIL_RESULT ' + json.dumps({k: v for k, v in m.items()"
    " if not isinstance(v, list)}, default=float), flush=True)"
)


def _die_with_parent() -> None:  # runs in the child before exec (Linux)
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except OSError:
        pass
    os.setsid()


def train_kwargs(cfg: dict[str, Any], out: Path) -> dict[str, Any]:
    kw: dict[str, Any] = {
        "preset": cfg["preset"],
        "seed": cfg["seed"],
        "out": str(out),  # result, curve, log
        "work": str(out),  # state.pt and checkpoint/: the job's own directory, never the repo's
        "score_source": cfg["score_source"],
        "threads": 1,
        "progress": True,
    }
    if cfg.get("env_steps") is not None:
        kw["env_steps"] = cfg["env_steps"]
    if cfg.get("final_eval_episodes") is not None:
        kw["final_eval_episodes"] = cfg["final_eval_episodes"]
    return kw


def run(ctx: Any) -> dict[str, Any]:
    try:
        import samil_core.training  # noqa: F401
    except ImportError as e:
        raise RuntimeError(f"samil_core.training is not available, cannot train: {e}") from e
    cfg = ctx.config
    out = ctx.dir / "run"
    kw = train_kwargs(cfg, out)
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1"}
    ctx.progress(0.0, "starting samil_core.training", force=True)
    log_path = ctx.dir / "train.log"
    proc = subprocess.Popen(
        [sys.executable, "-c", CHILD, json.dumps(kw)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        env=env,
        preexec_fn=_die_with_parent,
        cwd=str(Path(__file__).resolve().parents[2]),
    )
    state = {"frac": 0.0, "msg": "training", "result": None}

    def pump() -> None:
        with open(log_path, "w") as logf:
            buf = b""
            while chunk := proc.stdout.read1(4096) if proc.stdout else b"":
                logf.write(chunk.decode(errors="replace"))
                logf.flush()
                buf += chunk
                *lines, buf = re.split(rb"[\r\n]", buf)
                for raw in lines:
                    line = raw.decode(errors="replace").strip()
                    if line.startswith("SAMIL_RESULT "):
                        state["result"] = json.loads(line[len("SAMIL_RESULT ") :])
                    m = BAR.match(line)
                    if m:
                        n, total = int(m["n"]), max(int(m["total"]), 1)
                        if m["desc"].startswith("evaluate"):
                            state["frac"] = 0.9 + 0.1 * n / total
                            state["msg"] = f"final evaluation: {n}/{total} episodes"
                        else:
                            state["frac"] = 0.9 * n / total
                            state["msg"] = f"training: {n}/{total} env steps"

    reader = threading.Thread(target=pump, daemon=True)
    reader.start()
    try:
        while proc.poll() is None:
            ctx.progress(state["frac"], state["msg"])  # raises on cancel / worker stop
            time.sleep(0.2)
    except BaseException:
        _stop(proc)
        raise
    reader.join(timeout=5)
    ctx.add_artifact("train.log", log_path)
    if proc.returncode != 0:
        tail = log_path.read_text(errors="replace")[-800:]
        raise RuntimeError(f"training exited with code {proc.returncode}: ...{tail}")
    ckpt = out / "checkpoint"
    if not (ckpt / "manifest.json").is_file():
        raise RuntimeError(f"training finished without a checkpoint at {ckpt}")
    model_id = f"train-{ctx.job_id[:8]}"
    ctx.register_model(model_id, ckpt)
    ctx.add_artifact("checkpoint", ckpt)
    metrics = dict(state["result"] or {})
    metrics["model_id"] = model_id
    return metrics


def _stop(proc: subprocess.Popen) -> None:
    try:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(timeout=10)
    except (ProcessLookupError, subprocess.TimeoutExpired):
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait()
