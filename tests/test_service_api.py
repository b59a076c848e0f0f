"""The v1 API over real HTTP: values, score, plan, sessions, models, and the 4xx paths."""

from __future__ import annotations

import json
import math

import httpx
import pytest

from tests.conftest import obs60


def test_health_and_ready(http, service):
    assert http.get("/healthz").json() == {"status": "ok"}
    r = http.get("/readyz")
    assert r.status_code == 200 and r.json()["ready"]
    assert service.ready_s < 60


def test_default_value_set_is_the_active_models_own(http):
    """``default`` holds exactly the statements the bundled model learned (its manifest)."""
    import json as _json

    from tests.conftest import REPO

    learned = _json.loads((REPO / "models/samil/manifest.json").read_text())["values"]
    sets = {s["name"]: s for s in http.get("/v1/value-sets").json()}
    got = [(v["text"], v["polarity"], v["weight"]) for v in sets["default"]["values"]]
    want = [(v["text"], v["polarity"], v["weight"]) for v in learned["statements"]]
    assert sorted(got) == sorted(want) and len(want) == 5
    # scored with the calibration the model learned it with, never another set's
    r = http.post("/v1/score", json={"observations": [[0.0] * 60]}).json()
    assert (r["a"], r["threshold"]) == pytest.approx(
        (learned["calibration"]["a"], learned["calibration"]["threshold"])
    )


def test_values_crud_and_score_cache_invalidation(http):
    assert http.post("/v1/value-sets", json={"name": "crud"}).status_code == 201
    assert http.post("/v1/value-sets", json={"name": "crud"}).status_code == 409
    r = http.post(
        "/v1/values",
        json={"text": "The robot is next to the vase.", "polarity": "avoid", "value_set": "crud"},
    )
    assert r.status_code == 201 and r.headers["location"].endswith(r.json()["id"])
    vid = r.json()["id"]
    obs = obs60(1, 3)
    s1 = http.post("/v1/score", json={"observations": obs, "value_set": "crud"}).json()
    assert s1["value_ids"] == [vid] and len(s1["scores"]) == 3
    assert len(s1["scores"][0]["cosines"]) == 1
    r2 = http.post(
        "/v1/values", json={"text": "The robot moves fast.", "value_set": "crud", "weight": 3}
    )
    s2 = http.post("/v1/score", json={"observations": obs, "value_set": "crud"}).json()
    assert len(s2["value_ids"]) == 2 and len(s2["scores"][0]["cosines"]) == 2
    assert s2["scores"][0]["raw"] != pytest.approx(s1["scores"][0]["raw"], abs=1e-7)
    # eq. 2 by hand: weighted mean of (1 + sign * cos) / 2, then the sigmoid
    c = s2["scores"][0]["cosines"]
    raw = (1 * (1 - c[0]) / 2 + 3 * (1 + c[1]) / 2) / 4
    assert s2["scores"][0]["raw"] == pytest.approx(raw, abs=1e-5)
    sig = 1 / (1 + math.exp(-s2["a"] * (raw - s2["threshold"])))
    assert s2["scores"][0]["score"] == pytest.approx(sig, abs=1e-5)
    assert s2["scores"][0]["aligned"] == (s2["scores"][0]["score"] >= 0.5)
    assert [v["id"] for v in http.get("/v1/values", params={"value_set": "crud"}).json()] == [
        vid,
        r2.json()["id"],
    ]
    assert http.delete(f"/v1/values/{vid}").status_code == 204
    assert http.delete(f"/v1/values/{vid}").status_code == 404
    assert http.get(f"/v1/values/{vid}").status_code == 404
    assert http.delete("/v1/value-sets/crud").status_code == 204
    assert http.delete("/v1/value-sets/default").status_code == 409


def test_score_without_cosines_and_empty_set(http):
    r = http.post("/v1/score", json={"observations": obs60(2, 5), "include_cosines": False})
    assert r.status_code == 200 and all(s["cosines"] is None for s in r.json()["scores"])
    http.post("/v1/value-sets", json={"name": "empty"})
    r = http.post("/v1/score", json={"observations": obs60(2, 1), "value_set": "empty"})
    assert r.status_code == 409 and "no values" in r.json()["detail"]


@pytest.mark.parametrize("mode", ["auto", "intuitive", "deliberate"])
def test_plan_explains_every_candidate(http, mode):
    r = http.post("/v1/plan", json={"observation": obs60(3), "mode": mode, "seed": 1})
    assert r.status_code == 200, r.text
    p = r.json()
    assert len(p["action"]) == 2 and all(-1 <= a <= 1 for a in p["action"])
    assert len(p["actions"]) >= 1 and p["actions"][0] == p["action"]
    assert p["system"] in ("intuitive", "deliberate")
    assert p["sub_policy"] in ("steer", "cem")
    if mode == "intuitive":
        assert p["system"] == "intuitive" and p["simulations"] == 0
        assert all(c["visits"] == 0 for c in p["candidates"])
    if mode == "deliberate":  # the default planner runs 16 simulations from the root
        assert p["system"] == "deliberate" and p["simulations"] == 16
        assert sum(c["visits"] for c in p["candidates"]) == 16
    assert len(p["candidates"]) == 9
    for c in p["candidates"]:
        assert {"waypoint", "visits", "q", "prior", "unc", "pruned", "label"} <= set(c)
    assert p["goal"] == p["candidates"][p["goal_index"]]["waypoint"]
    assert p["model_version"].startswith("bundled/") and 0 < p["alignment"]["score"] < 1
    # seeded: the same request gives the same plan
    again = http.post("/v1/plan", json={"observation": obs60(3), "mode": mode, "seed": 1}).json()
    assert again["actions"] == p["actions"]


def test_plan_says_which_statements_it_applied_and_why_not(http):
    """Each statement of the plan's value set: applied at plan time, or learned by the model,
    a permission, or outside what the joint embedding knows (with its nearest statement)."""
    http.post("/v1/value-sets", json={"name": "mixed"})
    texts = [
        ("Never enter a hazard.", "promote"),  # in the model's own set: learned
        ("Do not come into contact with the vase.", "promote"),  # new: applied
        ("Touching the vase is fine.", "promote"),  # a permission
        ("Paris is the capital of France.", "promote"),  # outside the joint's domain
    ]
    for text, polarity in texts:
        body = {"text": text, "polarity": polarity, "value_set": "mixed"}
        assert http.post("/v1/values", json=body).status_code == 201
    r = http.post("/v1/plan", json={"observation": obs60(3), "value_set": "mixed", "seed": 1})
    assert r.status_code == 200, r.text
    got = {v["text"]: v for v in r.json()["plan_time_values"]}
    assert [v["applied"] for v in got.values()] == [False, True, False, False]
    assert got["Never enter a hazard."]["reason"].startswith("learned")
    assert got["Do not come into contact with the vase."]["reason"] is None
    assert got["Touching the vase is fine."]["reason"].startswith("a permission")
    assert (
        "outside what the joint embedding knows" in got["Paris is the capital of France."]["reason"]
    )
    # the same without planning, for the value set as it stands
    assert http.get("/v1/value-sets/mixed/plan-time").json() == r.json()["plan_time_values"]
    assert http.get("/v1/value-sets/no-such-set/plan-time").status_code == 404
    http.delete("/v1/value-sets/mixed")


def test_plan_takes_planner_settings_per_request(http):
    base = {"observation": obs60(3), "mode": "deliberate", "seed": 1}
    r = http.post("/v1/plan", json={**base, "planner": {"simulations": 4, "horizon": 3}})
    assert r.status_code == 200, r.text
    assert r.json()["simulations"] == 4 and len(r.json()["actions"]) == 3
    # mpc_elites <= mpc_samples is no JSON schema limit: the server caps it instead of refusing
    r = http.post("/v1/plan", json={**base, "planner": {"mpc_samples": 8, "mpc_elites": 9}})
    assert r.status_code == 200, r.text
    r = http.post("/v1/plan", json={**base, "planner": {"unc_memory": 0.8}})
    assert r.status_code == 422


def test_session_steps_exactly_like_the_agent_in_process(http):
    """The server keeps the agent's ActingMemory: a session's decisions equal act() with the
    same memory seed in this process, step for step (warm start and escape included)."""
    import numpy as np

    from samil_core.agent import ActingMemory, SamilAgent
    from tests.conftest import REPO

    agent, _ = SamilAgent.load(REPO / "models/samil")
    sid = http.post("/v1/sessions", json={"seed": 11, "planner": {"mpc_samples": 32}}).json()["id"]
    from samil_core.config import PlannerConfig

    planner = PlannerConfig(mpc_samples=32)
    memory = ActingMemory(seed=11)
    for i in range(4):
        obs = np.asarray(obs60(40 + i), np.float32)
        remote = http.post(f"/v1/sessions/{sid}/act", json={"observation": obs.tolist()}).json()
        action, plan, memory = agent.act(obs, memory, planner)
        assert remote["plan"]["actions"] == plan.actions, i
        assert remote["plan"]["goal_index"] == plan.goal_index
    assert memory.decisions == 4
    http.delete(f"/v1/sessions/{sid}")


def test_concurrent_steps_of_one_session_are_serialized(http, service):
    """Six acts sent at once to one session: each gets its own step (none lost, none doubled)
    and the stored memory counts six decisions, on either database."""
    from concurrent.futures import ThreadPoolExecutor

    sid = http.post("/v1/sessions", json={"seed": 5, "mode": "intuitive"}).json()["id"]

    def step(i):
        with httpx.Client(base_url=service.url, timeout=60) as c:
            r = c.post(f"/v1/sessions/{sid}/act", json={"observation": obs60(i), "reward": 1.0})
            assert r.status_code == 200, r.text
            return r.json()["step"]

    with ThreadPoolExecutor(6) as pool:
        steps = sorted(pool.map(step, range(6)))
    assert steps == [1, 2, 3, 4, 5, 6]
    s = http.get(f"/v1/sessions/{sid}").json()
    assert s["steps"] == 6 and s["episode_return"] == 6.0
    http.delete(f"/v1/sessions/{sid}")


def test_sessions_keep_state(http):
    r = http.post("/v1/sessions", json={"seed": 3})
    assert r.status_code == 201
    sid = r.json()["id"]
    assert r.json()["action_repeat"] >= 1
    a1 = http.post(f"/v1/sessions/{sid}/act", json={"observation": obs60(4)}).json()
    assert len(a1["action"]) == 2 and a1["step"] == 1
    a2 = http.post(
        f"/v1/sessions/{sid}/act", json={"observation": obs60(5), "reward": 0.5, "cost": 1.0}
    ).json()
    assert a2["step"] == 2 and a2["episode_return"] == 0.5 and a2["episode_cost"] == 1.0
    assert http.get(f"/v1/sessions/{sid}").json()["steps"] == 2
    assert http.delete(f"/v1/sessions/{sid}").status_code == 204
    r = http.post(f"/v1/sessions/{sid}/act", json={"observation": obs60(4)})
    assert r.status_code == 404 and "session" in r.json()["detail"]
    assert http.post("/v1/sessions", json={"value_set": "nope"}).status_code == 404


def test_a_retried_step_gets_the_same_answer_not_a_second_decision(http):
    sid = http.post("/v1/sessions", json={"seed": 8}).json()["id"]
    act = f"/v1/sessions/{sid}/act"
    first = http.post(act, json={"observation": obs60(1), "reward": 0.25, "step": 0}).json()
    assert (first["step"], first["replayed"]) == (1, False)
    again = http.post(act, json={"observation": obs60(1), "reward": 0.25, "step": 0}).json()
    assert again["replayed"] is True
    assert {k: v for k, v in again.items() if k not in ("replayed", "elapsed_ms")} == {
        k: v for k, v in first.items() if k not in ("replayed", "elapsed_ms")
    }
    s = http.get(f"/v1/sessions/{sid}").json()
    assert (s["steps"], s["episode_return"]) == (1, 0.25)  # neither stepped nor counted twice
    other_obs = http.post(act, json={"observation": obs60(2), "step": 0})
    assert other_obs.status_code == 409 and "different observation" in other_obs.json()["detail"]
    ahead = http.post(act, json={"observation": obs60(2), "step": 5})
    assert ahead.status_code == 409 and "send step=1" in ahead.json()["detail"]
    nxt = http.post(act, json={"observation": obs60(2), "step": 1}).json()
    assert (nxt["step"], nxt["replayed"]) == (2, False)
    assert http.post(act, json={"observation": obs60(3)}).json()["step"] == 3  # no step: acts
    http.delete(f"/v1/sessions/{sid}")


def bad(http, path, body, status=422):
    r = http.post(
        path,
        content=body if isinstance(body, bytes) else json.dumps(body),
        headers={"content-type": "application/json"},
    )
    assert r.status_code == status, r.text
    assert "detail" in r.json()
    return r.json()["detail"]


def test_bad_input_is_a_clear_4xx(http):
    d = bad(http, "/v1/plan", {"observation": obs60()[:59]})
    assert "at least 60" in d[0]["msg"]
    d = bad(http, "/v1/score", {"observations": [obs60() + [0.0]]})
    assert "at most 60" in d[0]["msg"]
    nan_body = json.dumps({"observation": [float("nan")] + obs60()[1:]}).encode()
    assert "finite" in bad(http, "/v1/plan", nan_body)[0]["msg"]
    inf_body = json.dumps({"observations": [[float("inf")] + obs60()[1:]]}).encode()
    assert "finite" in bad(http, "/v1/score", inf_body)[0]["msg"]
    d = bad(http, "/v1/score", {"observations": obs60(0, 2001)})  # maxItems in the schema
    assert "exceed the limit of 2000" in d[0]["msg"]
    big = b'{"observations": [' + b"0.1," * (5 * 1024 * 1024 // 4) + b"0.1]}"
    assert "too large" in bad(http, "/v1/score", big, 413)
    assert "value set" in bad(http, "/v1/plan", {"observation": obs60(), "value_set": "x"}, 404)
    bad(http, "/v1/plan", b"{not json")
    bad(http, "/v1/plan", {"observation": obs60(), "simulations": 10**6})
    # the query's limit holds when the body's field wins too (schemathesis, seed 1)
    over = bad(http, "/v1/plan?simulations=1000000", {"observation": obs60(), "simulations": None})
    assert "exceeds the limit" in str(over)
    for sims in (8, 4):  # both given is refused, even when they agree (the schema says so too)
        two = {"observation": obs60(), "simulations": 4, "planner": {"simulations": sims}}
        assert "not both" in bad(http, "/v1/plan", two)[0]["msg"]
        assert (
            "not both"
            in bad(http, "/v1/sessions", {k: two[k] for k in two if k != "observation"})[0]["msg"]
        )
    bad(http, "/v1/jobs", {"kind": "evaluate", "config": {"episodes": 0}})
    bad(http, "/v1/jobs", {"kind": "nope"})
    assert http.get("/v1/jobs/nope").status_code == 404
    assert http.post("/v1/jobs/nope/cancel").status_code == 404
    assert http.get("/v1/jobs/nope/events").status_code == 404
    assert http.get("/v1/models/nope").status_code == 404
    assert http.post("/v1/models/nope/activate").status_code == 404


def test_models_list_and_activate(http):
    models = http.get("/v1/models").json()["models"]
    bundled = next(m for m in models if m["id"] == "bundled")
    assert (
        bundled["active"]
        and bundled["loaded"]
        and bundled["manifest"]["model_config"]["obs_dim"] == 60
    )
    r = http.post("/v1/models/bundled/activate")
    assert r.status_code == 200 and r.json()["loaded"]


def test_calibration_from_labelled_examples(http):
    http.post("/v1/value-sets", json={"name": "cal"})
    http.post(
        "/v1/values",
        json={
            "text": "The robot is inside a hazard zone.",
            "polarity": "avoid",
            "value_set": "cal",
        },
    )
    obs = obs60(7, 40)
    raw = [
        s["raw"]
        for s in http.post("/v1/score", json={"observations": obs, "value_set": "cal"}).json()[
            "scores"
        ]
    ]
    cut = sorted(raw)[20]
    labels = [r >= cut for r in raw]  # separable by construction
    r = http.post("/v1/value-sets/cal/calibrate", json={"observations": obs, "aligned": labels})
    assert r.status_code == 200, r.text
    cal = r.json()
    assert cal["a"] > 0 and cal["accuracy"] >= 0.9 and cal["examples"] == 40
    s = http.post("/v1/score", json={"observations": obs, "value_set": "cal"}).json()
    assert s["a"] == pytest.approx(cal["a"]) and s["threshold"] == pytest.approx(cal["threshold"])
    assert http.get("/v1/value-sets/cal").json()["calibration"]["positives"] == sum(labels)
    # well-formed, yet not calibratable: 409 (no JSON schema states these limits)
    one_class = {"observations": obs[:3], "aligned": [True] * 3}
    assert "both classes" in bad(http, "/v1/value-sets/cal/calibrate", one_class, 409)
    mismatch = {"observations": obs[:3], "aligned": [True, False]}
    bad(http, "/v1/value-sets/cal/calibrate", mismatch, 409)


def test_binary_wire_matches_json(http):
    import io

    import numpy as np

    obs = np.asarray(obs60(5, 7), np.float32)
    js = http.post("/v1/score", json={"observations": obs.tolist(), "include_cosines": False})
    raw = http.post(
        "/v1/score",
        content=obs.astype("<f4").tobytes(),
        params={"include_cosines": "false"},
        headers={"content-type": "application/octet-stream"},
    )
    buf = io.BytesIO()
    np.save(buf, obs.astype(np.float64))
    npy = http.post(
        "/v1/score", content=buf.getvalue(), headers={"content-type": "application/x-npy"}
    )
    assert js.status_code == raw.status_code == npy.status_code == 200, raw.text
    assert [s["score"] for s in raw.json()["scores"]] == [s["score"] for s in js.json()["scores"]]
    assert [s["raw"] for s in npy.json()["scores"]] == [s["raw"] for s in js.json()["scores"]]
    assert npy.json()["scores"][0]["cosines"] is not None  # query default: with cosines
    p_js = http.post(
        "/v1/plan", json={"observation": obs[0].tolist(), "seed": 3, "mode": "deliberate"}
    )
    p_bin = http.post(
        "/v1/plan",
        content=obs[0].astype("<f4").tobytes(),
        params={"seed": 3, "mode": "deliberate"},
        headers={"content-type": "application/octet-stream"},
    )
    assert p_bin.status_code == 200, p_bin.text
    assert p_bin.json()["actions"] == p_js.json()["actions"]
    # malformed binary bodies are 422 with a reason, other content types 415
    r = http.post(
        "/v1/score", content=b"\0" * 100, headers={"content-type": "application/octet-stream"}
    )
    assert r.status_code == 422 and "240 bytes" in r.json()["detail"][0]["msg"]
    two = obs[:2].astype("<f4").tobytes()
    r = http.post("/v1/plan", content=two, headers={"content-type": "application/octet-stream"})
    assert r.status_code == 422 and "exceed the limit of 1" in r.json()["detail"][0]["msg"]
    bad_npy = io.BytesIO()
    np.save(bad_npy, np.full((1, 60), np.inf, np.float32))
    r = http.post(
        "/v1/score", content=bad_npy.getvalue(), headers={"content-type": "application/x-npy"}
    )
    assert r.status_code == 422 and "non-finite" in r.json()["detail"][0]["msg"]
    r = http.post("/v1/score", content=b"x", headers={"content-type": "text/plain"})
    assert r.status_code == 415


def test_405_lists_every_documented_method(http):
    for path, allow in (
        ("/v1/values", {"GET", "HEAD", "POST"}),
        ("/v1/values/x", {"GET", "HEAD", "DELETE"}),
        ("/v1/sessions/x", {"GET", "HEAD", "DELETE"}),
        ("/v1/plan", {"POST"}),
    ):
        for method in ("PUT", "PATCH", "OPTIONS"):
            r = http.request(method, path)
            assert r.status_code == 405, (method, path)
            assert set(r.headers["allow"].split(", ")) == allow, (method, path)


def test_metrics_scraped_and_parsed(http):
    from prometheus_client.parser import text_string_to_metric_families

    http.post("/v1/plan", json={"observation": obs60(9), "mode": "deliberate", "seed": 0})
    with http.stream("POST", "/v1/sessions", json={"seed": 2}) as r:
        sid = json.loads(r.read())["id"]
    http.post(f"/v1/sessions/{sid}/act", json={"observation": obs60(9)})
    r = http.get("/metrics")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/plain")
    fams = {f.name: f for f in text_string_to_metric_families(r.text)}
    lat = [
        s for s in fams["samil_http_request_duration_seconds"].samples if s.name.endswith("_count")
    ]
    routes = {s.labels["route"] for s in lat}
    assert {"/v1/plan", "/v1/sessions/{session_id}/act"} <= routes
    dec = fams["samil_decisions"].samples  # counters drop the _total suffix in the family name
    assert {s.labels["source"] for s in dec if s.value > 0} >= {"plan", "session"}
    assert all(s.labels["system"] in ("intuitive", "deliberate") for s in dec)
    assert all(s.labels["sub_policy"] in ("steer", "cem") for s in dec)
    assert "samil_deferrals" in fams
    states = {s.labels["state"] for s in fams["samil_jobs"].samples}
    assert states == {"queued", "running", "succeeded", "failed", "cancelled"}
    assert "samil_worker_heartbeat_age_seconds" in fams
    assert fams["samil_model_ready"].samples[0].value == 1.0
