"""``train``: a SAMIL training run, ``samil_core.training.train(TrainArgs)``, in a child process.

The child is the unit of cancellation (SIGTERM, then SIGKILL) and dies with the worker
(``PR_SET_PDEATHSIG``); with ``SAMIL_RAY_ADDRESS`` it is started by a Ray task instead (cancel
kills the task and the child with it). Progress comes from its progress bars in its log
(training env steps -> 0..90 %, the final evaluation episodes -> 90..100 %). The checkpoint it
writes is registered in the model registry as ``train-<job>``.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import time
from pathlib import Path
from typing import Any

from app.orphans import guarded

BAR = re.compile(r"^(?P<desc>[\w ]+?):\s+\d+%.*?\|\s*(?P<n>\d+)/(?P<total>\d+) \[")
CHILD = (
    "import json, sys, torch; from samil_core.training import TrainArgs, train;"
    "kw = json.loads(sys.argv[1]); preset = kw.pop('preset');"
    "args = TrainArgs.quick(**kw) if preset == 'quick' else TrainArgs(**kw);"
    "m = train(args); print('SAMIL_RESULT ' + json.dumps({k: v for k, v in m.items()"
    " if not isinstance(v, list)}, default=float), flush=True)"
)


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


class LocalCommand:
    """``python <args>`` as a child of this process, its output in ``log_path``."""

    def __init__(self, args: list[str], env: dict[str, str], cwd: str, log_path: str) -> None:
        with open(log_path, "wb") as logf:
            self.proc = subprocess.Popen(
                guarded(args, signal.SIGKILL),  # killed with this process, however it dies
                stdout=logf,
                stderr=subprocess.STDOUT,
                env={**os.environ, **env},
                cwd=cwd,
                start_new_session=True,
            )

    def poll(self) -> int | None:
        return self.proc.poll()

    def wait(self) -> int:
        return self.proc.wait()

    def stop(self) -> None:
        try:
            os.killpg(self.proc.pid, signal.SIGTERM)
            self.proc.wait(timeout=10)
        except (ProcessLookupError, subprocess.TimeoutExpired):
            try:
                os.killpg(self.proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            self.proc.wait()


class BarReader:
    """Progress from the tqdm bars and the result line in a growing log file."""

    def __init__(self, path: Path) -> None:
        self.path, self.pos, self.buf = path, 0, b""
        self.frac, self.msg, self.result = 0.0, "training", None

    def read(self) -> None:
        if not self.path.is_file():
            return
        with open(self.path, "rb") as f:
            f.seek(self.pos)
            chunk = f.read()
        self.pos += len(chunk)
        *lines, self.buf = re.split(rb"[\r\n]", self.buf + chunk)
        for raw in lines:
            line = raw.decode(errors="replace").strip()
            if line.startswith("SAMIL_RESULT "):
                self.result = json.loads(line[len("SAMIL_RESULT ") :])
            m = BAR.match(line)
            if m:
                n, total = int(m["n"]), max(int(m["total"]), 1)
                if m["desc"].startswith("evaluate"):
                    self.frac = 0.9 + 0.1 * n / total
                    self.msg = f"final evaluation: {n}/{total} episodes"
                else:
                    self.frac = 0.9 * n / total
                    self.msg = f"training: {n}/{total} env steps"


def run(ctx: Any) -> dict[str, Any]:
    from app.jobs import ray_tasks

    try:
        import samil_core.training  # noqa: F401
    except ImportError as e:
        raise RuntimeError(f"samil_core.training is not available, cannot train: {e}") from e
    cfg = ctx.config
    out = ctx.dir / "run"
    args = ["-c", CHILD, json.dumps(train_kwargs(cfg, out))]
    env = {"HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1"}
    cwd = str(Path(__file__).resolve().parents[2])
    ctx.progress(0.0, "starting samil_core.training", force=True)
    log_path = ctx.dir / "train.log"
    if ray_tasks.enabled(ctx.settings):
        proc: Any = ray_tasks.RayCommand(ctx.settings, args, env, cwd, str(log_path))
    else:
        proc = LocalCommand(args, env, cwd, str(log_path))
    bars = BarReader(log_path)
    try:
        while (code := proc.poll()) is None:
            bars.read()
            ctx.progress(bars.frac, bars.msg)  # raises on cancel / worker stop
            time.sleep(0.2)
    except BaseException:
        proc.stop()
        raise
    bars.read()
    ctx.add_artifact("train.log", log_path)
    if code != 0:
        tail = log_path.read_text(errors="replace")[-800:]
        raise RuntimeError(f"training exited with code {code}: ...{tail}")
    ckpt = out / "checkpoint"
    if not (ckpt / "manifest.json").is_file():
        raise RuntimeError(f"training finished without a checkpoint at {ckpt}")
    model_id = f"train-{ctx.job_id[:8]}"
    ctx.register_model(model_id, ckpt)
    ctx.add_artifact("checkpoint", ckpt)
    metrics = dict(bars.result or {})
    metrics["model_id"] = model_id
    return metrics
