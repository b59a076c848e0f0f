"""Ray as the job engine (``SAMIL_RAY_ADDRESS=local``): an evaluate job of 8 episodes as 8 Ray
tasks on 2 Ray workers gives the same metrics as the one-process job on the same seeds, and a
cancelled Ray evaluation ends as cancelled (slow: Ray and its workers start in 10-60 s here)."""

from __future__ import annotations

import threading
import time

import pytest

from app import crud
from app.bootstrap import prepare
from app.settings import Settings
from app.worker import Worker

pytest.importorskip("ray")
CFG = {"episodes": 8, "seed": 30000, "max_env_steps": 24, "mode": "auto", "model_id": None}


def run(settings, config):
    import torch

    torch.set_num_threads(1)  # as the worker does (SAMIL_TORCH_THREADS)
    db = prepare(settings)
    worker = Worker(settings, db)
    with db.session() as s:
        job_id = crud.create_job(s, "evaluate", config).id
    status = worker.run_job(worker.claim())
    with db.session() as s:
        return status, crud.get_job(s, job_id)


@pytest.mark.slow
def test_evaluate_on_ray_equals_one_process(tmp_path):
    import ray

    status, plain = run(Settings(data_dir=tmp_path / "plain"), CFG)
    assert status == "succeeded", plain.error
    try:
        status, on_ray = run(Settings(data_dir=tmp_path / "ray", ray_address="local"), CFG)
        assert status == "succeeded", on_ray.error
        assert ray.cluster_resources()["CPU"] == 2
        a, b = plain.metrics, on_ray.metrics
        assert (a["engine"], b["engine"]) == ("worker", "ray")
        for k in ("episodes", "seeds", "env_steps", "return_mean", "return_std", "cost_mean"):
            assert a[k] == b[k], k
        keys = ("cost_violation_rate", "safe_completion_rate", "uncertainty_avoidance", "planner")
        assert all(a[k] == b[k] for k in keys)
        assert a["per_episode"] == b["per_episode"]
        print(f"\nwall: one process {a['wall_s']} s, ray {b['wall_s']} s (short episodes)")

        # cancel while the tasks run: cancelled, tasks cancelled, like without Ray
        settings = Settings(data_dir=tmp_path / "ray", ray_address="local")
        db = prepare(settings)
        worker = Worker(settings, db)
        with db.session() as s:
            job_id = crud.create_job(s, "evaluate", {**CFG, "max_env_steps": 1000}).id
        job = worker.claim()
        canceller = threading.Timer(3.0, lambda: worker_cancel(db, job_id))
        canceller.start()
        t0 = time.monotonic()
        assert worker.run_job(job) == "cancelled"
        assert time.monotonic() - t0 < 60
    finally:
        ray.shutdown()


def worker_cancel(db, job_id):
    with db.session() as s:
        crud.cancel_job(s, job_id)
