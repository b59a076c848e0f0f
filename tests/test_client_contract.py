"""The client cannot drift from the server: its models equal openapi.json's components (fields,
types, required), and the async client runs an episode against a live service."""

from __future__ import annotations

import asyncio
import copy
import json
from typing import Any

import pytest
from pydantic import BaseModel

from app.openapi_export import DEFAULT_PATH
from clients import AsyncSamilClient
from clients.models import SCHEMA_NAMES
from tests.conftest import obs60

SPEC = json.loads(DEFAULT_PATH.read_text())
COMPONENTS = SPEC["components"]["schemas"]
RENAME = {cls.__name__: name for cls, name in SCHEMA_NAMES.items()}


def sig(schema: dict[str, Any]) -> Any:
    """A schema's type, without titles, descriptions, defaults or bounds."""
    if "$ref" in schema:
        name = schema["$ref"].rsplit("/", 1)[-1]
        return ("ref", RENAME.get(name, name))
    if "anyOf" in schema:
        return ("anyOf", tuple(sorted(repr(sig(s)) for s in schema["anyOf"])))
    if "const" in schema:
        return ("const", schema["const"])
    if "enum" in schema:
        return ("enum", tuple(sorted(schema["enum"])))
    t = schema.get("type")
    if t == "array":
        return ("array", sig(schema.get("items", {})))
    if t == "object":
        extra = schema.get("additionalProperties", True)
        return ("object", sig(extra) if isinstance(extra, dict) else extra)
    return (t, schema.get("format"))


def shape(schema: dict[str, Any]) -> dict[str, Any]:
    props = schema.get("properties", {})
    return {
        "fields": sorted(props),
        "required": sorted(schema.get("required", [])),
        "types": {k: sig(v) for k, v in props.items()},
    }


def differences(model: type[BaseModel], component: dict[str, Any]) -> dict[str, Any]:
    mine = shape(model.model_json_schema(ref_template="#/components/schemas/{model}"))
    theirs = shape(component)
    return {k: (mine[k], theirs[k]) for k in mine if mine[k] != theirs[k]}


@pytest.mark.parametrize("model", list(SCHEMA_NAMES), ids=lambda m: m.__name__)
def test_client_model_equals_the_schema(model):
    assert differences(model, COMPONENTS[SCHEMA_NAMES[model]]) == {}


def test_every_response_body_has_a_client_model():
    mirrored = set(SCHEMA_NAMES.values())
    for path, ops in SPEC["paths"].items():
        for method, op in ops.items():
            for code, resp in op["responses"].items():
                if not code.startswith("2"):
                    continue
                schema = resp.get("content", {}).get("application/json", {}).get("schema", {})
                ref = schema.get("$ref") or schema.get("items", {}).get("$ref")
                if ref:
                    assert ref.rsplit("/", 1)[-1] in mirrored, (method, path, ref)


def test_the_drift_check_catches_drift():
    from clients.models import Job, Plan

    job = copy.deepcopy(COMPONENTS["JobOut"])
    job["properties"]["new_field"] = {"type": "string"}
    job["required"].append("new_field")
    assert set(differences(Job, job)) == {"fields", "required", "types"}
    plan = copy.deepcopy(COMPONENTS["PlanOut"])
    plan["properties"]["simulations"] = {"type": "number"}
    assert set(differences(Plan, plan)) == {"types"}


@pytest.mark.postgresql_slow
def test_async_client_runs_an_episode(service):
    import numpy as np
    import safety_gymnasium

    async def episode() -> dict[str, Any]:
        env = safety_gymnasium.make("SafetyPointGoal1-v0")
        obs, _ = env.reset(seed=10000)
        steps = decisions = 0
        ret = cost = 0.0
        async with AsyncSamilClient(service.url) as c:
            assert await c.wait_ready(5) >= 0
            plan, score = await asyncio.gather(
                c.plan(obs60(4), seed=0, binary=True), c.score(obs60(4, 3), binary=True)
            )
            assert len(plan.candidates) == 9 and len(score.scores) == 3
            async with await c.session(seed=3) as s:
                while steps < 24:
                    out = await s.act(obs.tolist())
                    decisions += 1
                    for _ in range(s.action_repeat):
                        obs, r, co, term, trunc, _ = env.step(np.asarray(out.action, np.float32))
                        ret, cost, steps = ret + float(r), cost + float(co), steps + 1
                        if term or trunc:
                            break
            job = await c.submit_job("evaluate", {"episodes": 1, "max_env_steps": 8})
            events = [ev async for ev in c.events(job.id, timeout_s=300)]
        env.close()
        return {"steps": steps, "decisions": decisions, "events": events, "job": job}

    out = asyncio.run(episode())
    assert out["steps"] >= 24 and out["decisions"] >= 1
    names = [e for e, _ in out["events"]]
    assert names[0] == "job" and names[-1] == "end"
    assert out["events"][-1][1] == {"id": out["job"].id, "status": "succeeded"}


def test_async_client_has_the_sync_clients_calls(service):
    """Every public call of ``SamilClient`` exists on ``AsyncSamilClient`` (a coroutine there,
    ``aclose`` for ``close``); its value-set, model and metrics calls work on a live service."""
    import inspect

    from clients.samil_client import SamilClient

    def public(cls: type) -> set[str]:
        return {n for n, f in inspect.getmembers(cls, inspect.isfunction) if not n.startswith("_")}

    assert public(SamilClient) - {"close", "healthy"} <= public(AsyncSamilClient)

    async def calls() -> None:
        async with AsyncSamilClient(service.url) as c:
            await c.create_value_set("async-set", "from the async client")
            v = await c.add_value("Keep clear of the vase.", value_set="async-set")
            assert [x.id for x in await c.values("async-set")] == [v.id]
            assert "async-set" in {s.name for s in await c.value_sets()}
            assert (await c.value_set("async-set")).description == "from the async client"
            assert [p.applied for p in await c.plan_time_values("async-set")] == [True]
            await c.delete_value(v.id)
            await c.delete_value_set("async-set")
            assert "async-set" not in {s.name for s in await c.value_sets()}
            assert (await c.activate_model("bundled")).active
            assert "bundled" in {m.id for m in await c.models()}
            assert "samil_" in await c.metrics()

    asyncio.run(calls())
