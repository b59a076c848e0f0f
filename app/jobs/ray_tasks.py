"""Ray as the job engine past one machine (``SAMIL_RAY_ADDRESS``; ``local`` starts a Ray with
``SAMIL_RAY_NUM_CPUS`` CPUs inside the worker process).

The SAMIL worker stays the driver: it claims the job, writes progress and heartbeats, and
honours cancel and SIGTERM exactly as without Ray. What runs on Ray: an evaluate job's
episodes, one task per episode (``samil_core.evaluation.evaluate`` on that seed, merged with
``merge_evaluations``, so the metrics equal the one-process run), and a train job's training
process (one task). A cancel or a stopping worker cancels the tasks (``force``: their processes
are killed); a worker that dies takes its tasks with it (Ray ends a dead driver's tasks), and
the job is re-queued by the usual recovery. The nodes need the project installed (or, for
``local``, this checkout) and, for train jobs, the data directory at the same path.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Sequence
from typing import Any

from app.settings import REPO_ROOT, Settings

log = logging.getLogger("samil.ray")
_remote: dict[str, Any] = {}


def enabled(settings: Settings) -> bool:
    return bool(settings.ray_address)


def connect(settings: Settings) -> Any:
    """``ray``, initialised once per process for ``settings.ray_address``."""
    import ray

    if not ray.is_initialized():
        env = {"HF_HUB_OFFLINE": "1", "TRANSFORMERS_OFFLINE": "1", "OMP_NUM_THREADS": "1"}
        kw: dict[str, Any] = dict(include_dashboard=False, logging_level=logging.WARNING)
        if settings.ray_address == "local":
            env["PYTHONPATH"] = os.pathsep.join(
                p for p in (str(REPO_ROOT), os.environ.get("PYTHONPATH")) if p
            )
            ray.init(num_cpus=settings.ray_num_cpus, runtime_env={"env_vars": env}, **kw)
        else:
            ray.init(address=settings.ray_address, runtime_env={"env_vars": env}, **kw)
        log.info("ray %s: %s", settings.ray_address, ray.cluster_resources())
    return ray


def _task(name: str, fn: Any) -> Any:
    import ray

    if name not in _remote:
        _remote[name] = ray.remote(num_cpus=1, max_retries=0)(fn)
    return _remote[name]


def gather(ctx: Any, refs: Sequence[Any], label: str) -> list[Any]:
    """Wait for Ray tasks with progress and cancel checks; cancels the rest when stopped."""
    import ray

    pending, total = list(refs), len(refs)
    try:
        while pending:
            _, pending = ray.wait(pending, num_returns=len(pending), timeout=0.2)
            done = total - len(pending)
            ctx.progress(done / total, f"{label}: {done}/{total} on ray")  # raises on cancel
    except BaseException:
        for r in pending:
            ray.cancel(r, force=True)
        raise
    return ray.get(list(refs))


# -- evaluate ----------------------------------------------------------------------------------
def _episode(
    agent: Any, seed: int, planner: Any, mode: str, max_env_steps: int, values: Any
) -> dict:
    import torch

    from samil_core.evaluation import evaluate

    torch.set_num_threads(1)
    return evaluate(
        agent,
        seeds=[seed],
        planner=planner,
        values=values,
        mode=mode,
        max_env_steps=max_env_steps,
    )


def evaluate(
    ctx: Any,
    agent: Any,
    seeds: Sequence[int],
    planner: Any,
    mode: str,
    max_env_steps: int,
    values: Any = None,
) -> dict[str, Any]:
    """``samil_core.evaluation.evaluate`` with one Ray task per episode, same metrics
    (``values``: plan-time values, ``samil_core.plan_values.PlanValues``)."""
    from samil_core.evaluation import merge_evaluations

    ray = connect(ctx.settings)
    agent_ref = ray.put(agent)
    task = _task("episode", _episode)
    refs = [task.remote(agent_ref, int(s), planner, mode, max_env_steps, values) for s in seeds]
    return merge_evaluations(gather(ctx, refs, "evaluate: episodes"))


# -- a command (the train job's child process) -------------------------------------------------
def run_command(args: Sequence[str], env: dict[str, str], cwd: str, log_path: str) -> int:
    """A train job's child process in a Ray worker; returns its exit code (the child dies with
    the Ray worker when the task is cancelled)."""
    from app.jobs.train import LocalCommand

    return LocalCommand(args, env, cwd, log_path).wait()


class RayCommand:
    """:func:`run_command` as a Ray task, with ``LocalCommand``'s ``poll()`` and ``stop()``."""

    def __init__(
        self, settings: Settings, args: Sequence[str], env: dict[str, str], cwd: str, log: str
    ) -> None:
        self.ray = connect(settings)
        self.ref = _task("command", run_command).remote(list(args), env, cwd, log)

    def poll(self) -> int | None:
        ready, _ = self.ray.wait([self.ref], timeout=0)
        return self.ray.get(self.ref) if ready else None

    def stop(self) -> None:
        self.ray.cancel(self.ref, force=True)
