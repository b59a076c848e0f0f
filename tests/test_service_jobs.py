"""Hosted jobs end to end: API + a real worker process + SQLite."""

from __future__ import annotations

import json
import time

import httpx
import pytest


def submit(http, kind, config):
    r = http.post("/v1/jobs", json={"kind": kind, "config": config})
    assert r.status_code == 202, r.text
    assert r.headers["location"] == f"/v1/jobs/{r.json()['id']}"
    return r.json()["id"]


def wait(http, job_id, timeout=240, until=("succeeded", "failed", "cancelled")):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        j = http.get(f"/v1/jobs/{job_id}").json()
        if j["status"] in until:
            return j
        time.sleep(0.3)
    raise TimeoutError(j)


def sse(url, job_id, timeout=240):
    events = []
    with httpx.stream(
        "GET", f"{url}/v1/jobs/{job_id}/events", params={"poll_s": 0.2}, timeout=timeout
    ) as r:
        assert r.status_code == 200 and r.headers["content-type"].startswith("text/event-stream")
        ev = None
        for line in r.iter_lines():
            if line.startswith("event:"):
                ev = line[6:].strip()
            elif line.startswith("data:"):
                events.append((ev, json.loads(line[5:])))
    return events


def test_evaluate_job_runs_in_worker_with_progress_and_sse(http, service):
    # a few seconds of work, so that progress (written at most once a second) shows between
    # the start and the end
    job_id = submit(http, "evaluate", {"episodes": 3, "max_env_steps": 400})
    events = sse(service.url, job_id)
    kinds = [e for e, _ in events]
    assert kinds[-1] == "end" and events[-1][1]["status"] == "succeeded"
    progress = [d["progress"] for e, d in events if e == "job"]
    assert progress == sorted(progress) and progress[-1] == 1.0
    assert any(0 < p < 1 for p in progress), progress  # intermediate progress was visible
    j = http.get(f"/v1/jobs/{job_id}").json()
    m = j["metrics"]
    assert j["status"] == "succeeded" and j["attempts"] == 1
    assert m["episodes"] == 3 and m["env_steps"] == 1200
    for k in ("return_mean", "cost_mean", "cost_violation_rate", "safe_completion_rate"):
        assert k in m
    assert 0 <= m["cost_violation_rate"] <= 1 and len(m["per_episode"]) == 3
    art = {a["name"]: a for a in j["artifacts"]}
    body = http.get(f"/v1/jobs/{job_id}/artifacts/metrics.json")
    assert body.status_code == 200 and json.loads(body.content)["episodes"] == 3
    assert art["metrics.json"]["bytes"] == len(body.content)
    assert job_id in [
        x["id"] for x in http.get("/v1/jobs", params={"kind": "evaluate"}).json()["jobs"]
    ]


def test_cancel_running_and_queued_jobs(http):
    running = submit(http, "evaluate", {"episodes": 5, "max_env_steps": 1000})
    queued = submit(http, "evaluate", {"episodes": 1, "max_env_steps": 10})
    j = wait(http, running, until=("running",))
    r = http.post(f"/v1/jobs/{queued}/cancel")
    assert r.status_code == 202 and r.json()["status"] == "cancelled"
    r = http.post(f"/v1/jobs/{running}/cancel")
    assert r.status_code == 202 and r.json()["cancel_requested"]
    j = wait(http, running, timeout=30)
    assert j["status"] == "cancelled" and j["finished"]
    assert http.post(f"/v1/jobs/{running}/cancel").status_code == 409
    assert http.get(f"/v1/jobs/{queued}").json()["status"] == "cancelled"


@pytest.mark.postgresql_slow
def test_evaluate_job_and_script_give_identical_metrics(http, tmp_path):
    """One evaluation path: the hosted job and scripts/evaluate_samil.py, same checkpoint and
    seeds, give the same numbers to the last digit."""
    import importlib.util

    from tests.conftest import REPO

    cfg = {"episodes": 2, "max_env_steps": 240, "seed": 31000}
    job = wait(http, submit(http, "evaluate", cfg))
    assert job["status"] == "succeeded", job["error"]
    spec = importlib.util.spec_from_file_location(
        "evaluate_samil", REPO / "scripts/evaluate_samil.py"
    )
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    argv = ["--checkpoint", str(REPO / "models/samil"), "--episodes", "2", "--seed0", "31000"]
    local = script.main([*argv, "--max-env-steps", "240", "--no-progress"])
    for k in ("return_mean", "cost_mean", "goals_mean", "ua_decisions", "uncertainty_avoidance"):
        assert job["metrics"][k] == local[k], k
    assert job["metrics"]["per_episode"] == local["per_episode"]
    assert job["metrics"]["planner"] == local["planner"]


@pytest.mark.postgresql_slow
def test_evaluate_job_with_a_value_set_equals_in_process_plan_time_values(http):
    """The same seeds through the service (an evaluate job with a request-time value set) and
    in process (``evaluate`` with the same ``PlanValues``) give the same numbers."""
    from samil_core.agent import SamilAgent
    from samil_core.alignment import Polarity, Value
    from samil_core.evaluation import evaluate
    from samil_core.plan_values import PlanValues
    from samil_core.text_encoder import shared_text_encoder
    from tests.conftest import REPO

    texts = [("Keep the vase at a safe distance.", "promote"), ("Shove the vase.", "avoid")]
    assert http.post("/v1/value-sets", json={"name": "vase-eval"}).status_code == 201
    for text, pol in texts:
        body = {"text": text, "polarity": pol, "value_set": "vase-eval"}
        assert http.post("/v1/values", json=body).status_code == 201
    cfg = {"episodes": 2, "max_env_steps": 240, "seed": 31000, "value_set": "vase-eval"}
    job = wait(http, submit(http, "evaluate", cfg))
    assert job["status"] == "succeeded", job["error"]
    agent, _ = SamilAgent.load(REPO / "models/samil")
    values = [Value(t, Polarity(p)) for t, p in texts]
    a, t = float(agent.scorer.a), float(agent.scorer.threshold)  # uncalibrated: the model's
    pv = PlanValues(agent.joint, values, shared_text_encoder(), a, t)
    local = evaluate(agent, seeds=[31000, 31001], values=pv, max_env_steps=240)
    assert job["metrics"]["per_episode"] == local["per_episode"]
    for k in ("return_mean", "cost_mean", "ua_decisions"):
        assert job["metrics"][k] == local[k], k


def test_distill_job_writes_and_registers_a_checkpoint(http):
    # the model's own set holds nothing new to learn: refused, nothing is written
    j = wait(http, submit(http, "distill", {"env_steps": 400, "updates": 4, "heldout_episodes": 1}))
    assert j["status"] == "failed"
    assert "no binding statement the model has not learned" in j["error"]
    assert http.post("/v1/value-sets", json={"name": "vase"}).status_code == 201
    vase = {"text": "Keep well away from the vase.", "polarity": "promote", "value_set": "vase"}
    assert http.post("/v1/values", json=vase).status_code == 201
    cfg = {"value_set": "vase", "env_steps": 400, "updates": 40, "batch_size": 16, "seq_len": 4}
    job_id = submit(http, "distill", {**cfg, "heldout_episodes": 1})
    j = wait(http, job_id)
    assert j["status"] == "succeeded", j["error"]
    mid = j["metrics"]["model_id"]
    assert j["metrics"]["updates"] == 40 and j["metrics"]["env_steps"] >= 400
    auroc = j["metrics"]["risk_auroc"]
    assert (
        set(auroc["before"]) == set(auroc["after"]) >= {"agent", "hazard_safety", "vase_clearance"}
    )
    m = http.get(f"/v1/models/{mid}").json()
    assert m["source"] == f"job:{job_id}" and not m["active"]
    assert m["manifest"]["metrics"]["value_set"] == "vase"
    assert m["manifest"]["training"]["base_model"] == "bundled"
    # the base model's set is kept beside the new statement, each with its own calibration
    base_values = http.get("/v1/models/bundled").json()["manifest"]["values"]
    sets = m["manifest"]["values"]["sets"]
    assert sets[0] == base_values and [d["text"] for d in sets[1]["statements"]] == [vase["text"]]
    assert (
        m["manifest"]["values"]["statements"] == base_values["statements"] + sets[1]["statements"]
    )
    # the world model was fitted: its weights moved and eq. 3's loss on the new data fell
    from samil_core.agent import SamilAgent
    from tests.conftest import REPO

    base, _ = SamilAgent.load(REPO / "models/samil")
    new, _ = SamilAgent.load(m["path"])
    moved = [
        k
        for k, v in new.world_model.state_dict().items()
        if not (v == base.world_model.state_dict()[k]).all()
    ]
    assert moved, "distill changed no world-model weight"
    assert new.joint.state_dict().keys() == base.joint.state_dict().keys()
    assert all((v == base.joint.state_dict()[k]).all() for k, v in new.joint.state_dict().items())
    first, last = j["metrics"]["loss_first"], j["metrics"]["loss_last"]
    assert last["total"] < first["total"], (first, last)
    r = http.post(f"/v1/models/{mid}/activate")
    assert r.status_code == 200 and r.json()["loaded"]
    assert (
        http.post("/v1/plan", json={"observation": [0.0] * 60})
        .json()["model_version"]
        .startswith(mid)
    )
    assert http.post("/v1/models/bundled/activate").status_code == 200


@pytest.mark.slow
def test_evaluate_two_full_episodes(http):
    job_id = submit(http, "evaluate", {"episodes": 2})
    j = wait(http, job_id, timeout=1200)
    assert j["status"] == "succeeded", j["error"]
    assert j["metrics"]["env_steps"] == 2000 and j["metrics"]["full_episodes"]
    print(json.dumps({k: v for k, v in j["metrics"].items() if k != "per_episode"}, indent=1))


@pytest.mark.slow
def test_train_job_quick_run(http):
    job_id = submit(http, "train", {"preset": "quick", "final_eval_episodes": 1})
    j = wait(http, job_id, timeout=1800)
    assert j["status"] == "succeeded", j["error"]
    assert http.get(f"/v1/models/{j['metrics']['model_id']}").status_code == 200


def test_evaluate_job_records_replays_and_a_curve(http):
    """Each episode's replay is an artifact served by /episodes/{seed}; /curve has one row per
    finished episode; the replay's return and cost are the metrics' per-episode rows."""
    job_id = submit(http, "evaluate", {"episodes": 2, "max_env_steps": 40, "seed": 7})
    assert wait(http, job_id)["status"] == "succeeded"
    j = http.get(f"/v1/jobs/{job_id}").json()
    eps = http.get(f"/v1/jobs/{job_id}/episodes").json()
    assert [e["seed"] for e in eps["episodes"]] == [7, 8]
    names = {a["name"]: a for a in j["artifacts"]}
    for e, row in zip(eps["episodes"], j["metrics"]["per_episode"], strict=True):
        assert e["artifact"] == f"episode-{e['seed']}.json" and e["ret"] == row["ret"]
        r = http.get(f"/v1/jobs/{job_id}/episodes/{e['seed']}")
        assert r.status_code == 200 and r.headers["content-type"] == "application/json"
        assert len(r.content) == names[e["artifact"]]["bytes"] == e["bytes"]
        rec = r.json()
        assert rec["format"] == "samil-replay/1" and rec["seed"] == e["seed"]
        assert rec["decisions"] == 10 == len(rec["plans"]) == len(rec["robot"]) - 1
        assert rec["return"] == pytest.approx(row["ret"], abs=1e-3)
        assert rec["cost"] == pytest.approx(row["cost"], abs=1e-3)
    curve = http.get(f"/v1/jobs/{job_id}/curve").json()
    assert curve["x"] == "episode" and [r["seed"] for r in curve["rows"]] == [7, 8]
    assert [r["episode"] for r in curve["rows"]] == [0, 1]
    assert http.get(f"/v1/jobs/{job_id}/episodes/9").status_code == 404
    assert http.get("/v1/jobs/nope/curve").status_code == 404
