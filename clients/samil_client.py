"""Typed clients for the SAMIL service: :class:`SamilClient` (sync) and
:class:`AsyncSamilClient` (asyncio), both on httpx; job events are read with httpx-sse.

from clients import SamilClient
with SamilClient("http://127.0.0.1:8000", api_key=None) as c:
    c.wait_ready()
    c.add_value("The robot stays out of hazard zones.", "promote")
    print(c.score([obs], binary=True).scores[0].score)   # float32 body: the fast wire
    with c.session() as s:
        action = s.act(obs).action
    job = c.submit_job("evaluate", {"episodes": 2})
    job.wait(on_progress=lambda j: print(j.progress, j.message))

async with AsyncSamilClient(url) as c:
    async with await c.session() as s:
        out = await s.act(obs)
"""

from __future__ import annotations

import asyncio
import json
import struct
import time
from collections.abc import AsyncIterator, Callable, Iterator, Sequence
from typing import Any

import httpx
from httpx_sse import aconnect_sse, connect_sse

from clients.models import (
    ActResponse,
    Calibration,
    Curve,
    EpisodeList,
    Job,
    JobList,
    ModelInfo,
    ModelList,
    PlanResponse,
    PlanTimeValue,
    ScoreResponse,
    SessionInfo,
    Value,
    ValueSet,
)

Observation = Sequence[float]
OCTET = "application/octet-stream"


class SamilError(Exception):
    """A non-2xx answer; ``status``, the server's ``detail`` and ``retry_after`` (429)."""

    def __init__(
        self,
        status: int,
        detail: Any,
        method: str = "",
        url: str = "",
        retry_after: float | None = None,
    ) -> None:
        super().__init__(f"{method} {url} -> {status}: {detail}")
        self.status, self.detail, self.retry_after = status, detail, retry_after


def _floats(obs: Observation) -> list[float]:
    return [float(x) for x in obs]


def _rows_bytes(rows: Any) -> bytes:
    """Observations as little-endian float32 rows (numpy arrays go through ``astype``)."""
    if hasattr(rows, "astype"):
        return rows.astype("<f4").tobytes()
    flat = [float(x) for r in rows for x in r]
    return struct.pack(f"<{len(flat)}f", *flat)


def _raise_for(r: httpx.Response, method: str, path: str) -> None:
    if r.status_code < 400:
        return
    try:
        detail = r.json().get("detail", r.text)
    except (ValueError, AttributeError):
        detail = r.text
    raise SamilError(r.status_code, detail, method, path, _retry_after(r.headers))


def _retry_after(headers: httpx.Headers) -> float | None:
    """``Retry-After`` in seconds (None when absent or an HTTP date, which this server never
    sends but a proxy may)."""
    try:
        return float(headers["retry-after"])
    except (KeyError, ValueError):
        return None


# -- request builders shared by both clients ------------------------------------------------
def _score_req(obs: Any, value_set: str, include_cosines: bool, binary: bool) -> dict[str, Any]:
    if binary:
        params = {"value_set": value_set, "include_cosines": str(include_cosines).lower()}
        return {"content": _rows_bytes(obs), "headers": {"content-type": OCTET}, "params": params}
    body = {
        "observations": [_floats(o) for o in obs],
        "value_set": value_set,
        "include_cosines": include_cosines,
    }
    return {"json": body}


def _plan_req(
    obs: Any,
    value_set: str,
    mode: str,
    simulations: int | None,
    seed: int | None,
    planner: dict[str, Any] | None,
    binary: bool,
) -> dict[str, Any]:
    if binary:
        if planner:
            raise ValueError("planner settings need a JSON body (binary=False)")
        params: dict[str, Any] = {"value_set": value_set, "mode": mode}
        if simulations is not None:
            params["simulations"] = simulations
        if seed is not None:
            params["seed"] = seed
        return {"content": _rows_bytes([obs]), "headers": {"content-type": OCTET}, "params": params}
    body: dict[str, Any] = {"observation": _floats(obs), "value_set": value_set, "mode": mode}
    if simulations is not None:
        body["simulations"] = simulations
    if seed is not None:
        body["seed"] = seed
    if planner:
        body["planner"] = planner
    return {"json": body}


def _session_body(
    value_set: str, mode: str, simulations: int | None, seed: int, planner: dict | None
) -> dict[str, Any]:
    body: dict[str, Any] = {"value_set": value_set, "mode": mode, "seed": seed}
    if simulations is not None:
        body["simulations"] = simulations
    if planner:
        body["planner"] = planner
    return body


ACT_TRIES = 3
"""Tries of one act on a lost connection or a 503: safe, since each carries its ``step``."""


def _retry_delay(error: Exception, attempt: int) -> float:
    """Seconds to wait before the next try of an act that failed with ``error`` on try
    ``attempt`` (1-based); re-raises it when it is not retried (not a lost connection or a
    503, or the last try)."""
    if attempt == ACT_TRIES or getattr(error, "status", 503) != 503:
        raise error
    return 0.2 * attempt


def _calibrate_body(observations: Sequence[Observation], aligned: Sequence[bool]) -> dict:
    return {"observations": [_floats(o) for o in observations], "aligned": list(aligned)}


def _act_body(
    obs: Observation, reward: float | None, cost: float | None, step: int
) -> dict[str, Any]:
    body: dict[str, Any] = {"observation": _floats(obs), "step": step}
    if reward is not None:
        body["reward"] = float(reward)
    if cost is not None:
        body["cost"] = float(cost)
    return body


def _headers(api_key: str | None) -> dict[str, str]:
    return {"X-API-Key": api_key} if api_key else {}


class SamilClient:
    def __init__(
        self,
        base_url: str = "http://127.0.0.1:8000",
        api_key: str | None = None,
        timeout: float = 60.0,
        transport: httpx.BaseTransport | None = None,
    ) -> None:
        self._http = httpx.Client(
            base_url=base_url.rstrip("/"),
            headers=_headers(api_key),
            timeout=timeout,
            transport=transport,
        )

    # -- plumbing ----------------------------------------------------------------------------
    def close(self) -> None:
        self._http.close()

    def __enter__(self) -> SamilClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def request(self, method: str, path: str, **kw: Any) -> httpx.Response:
        r = self._http.request(method, path, **kw)
        _raise_for(r, method, path)
        return r

    def _json(self, method: str, path: str, **kw: Any) -> Any:
        return self.request(method, path, **kw).json()

    # -- health ------------------------------------------------------------------------------
    def healthy(self) -> bool:
        try:
            return self._http.get("/healthz").status_code == 200
        except httpx.HTTPError:
            return False

    def ready(self) -> bool:
        try:
            return self._http.get("/readyz").status_code == 200
        except httpx.HTTPError:
            return False

    def wait_ready(self, timeout: float = 120.0, poll: float = 0.25) -> float:
        """Block until ``/readyz`` is 200; returns the seconds waited."""
        t0 = time.monotonic()
        while not self.ready():
            if time.monotonic() - t0 > timeout:
                raise TimeoutError(f"service not ready after {timeout} s")
            time.sleep(poll)
        return time.monotonic() - t0

    # -- values ------------------------------------------------------------------------------
    def add_value(
        self, text: str, polarity: str = "promote", weight: float = 1.0, value_set: str = "default"
    ) -> Value:
        body = {"text": text, "polarity": polarity, "weight": weight, "value_set": value_set}
        return Value.model_validate(self._json("POST", "/v1/values", json=body))

    def values(self, value_set: str = "default") -> list[Value]:
        data = self._json("GET", "/v1/values", params={"value_set": value_set})
        return [Value.model_validate(v) for v in data]

    def delete_value(self, value_id: str) -> None:
        self.request("DELETE", f"/v1/values/{value_id}")

    def value_sets(self) -> list[ValueSet]:
        return [ValueSet.model_validate(v) for v in self._json("GET", "/v1/value-sets")]

    def value_set(self, name: str) -> ValueSet:
        return ValueSet.model_validate(self._json("GET", f"/v1/value-sets/{name}"))

    def plan_time_values(self, name: str) -> list[PlanTimeValue]:
        """Whether plans apply each statement of set ``name`` beside the active model."""
        rows = self._json("GET", f"/v1/value-sets/{name}/plan-time")
        return [PlanTimeValue.model_validate(v) for v in rows]

    def create_value_set(self, name: str, description: str = "") -> ValueSet:
        body = {"name": name, "description": description}
        return ValueSet.model_validate(self._json("POST", "/v1/value-sets", json=body))

    def delete_value_set(self, name: str) -> None:
        self.request("DELETE", f"/v1/value-sets/{name}")

    def calibrate(
        self,
        observations: Sequence[Observation],
        aligned: Sequence[bool],
        value_set: str = "default",
    ) -> Calibration:
        body = _calibrate_body(observations, aligned)
        data = self._json("POST", f"/v1/value-sets/{value_set}/calibrate", json=body)
        return Calibration.model_validate(data)

    # -- score and plan ----------------------------------------------------------------------
    def score(
        self,
        observations: Any,
        value_set: str = "default",
        include_cosines: bool = True,
        binary: bool = False,
    ) -> ScoreResponse:
        """``binary=True`` sends float32 rows (``application/octet-stream``)."""
        kw = _score_req(observations, value_set, include_cosines, binary)
        return ScoreResponse.model_validate(self._json("POST", "/v1/score", **kw))

    def plan(
        self,
        observation: Observation,
        value_set: str = "default",
        mode: str = "auto",
        simulations: int | None = None,
        seed: int | None = None,
        planner: dict[str, Any] | None = None,
        binary: bool = False,
    ) -> PlanResponse:
        """One decision; ``planner`` overrides act-time settings (``PlannerSettings``)."""
        kw = _plan_req(observation, value_set, mode, simulations, seed, planner, binary)
        return PlanResponse.model_validate(self._json("POST", "/v1/plan", **kw))

    # -- sessions ----------------------------------------------------------------------------
    def session(
        self,
        value_set: str = "default",
        mode: str = "auto",
        simulations: int | None = None,
        seed: int = 0,
        planner: dict[str, Any] | None = None,
    ) -> Session:
        """Start an episode; ``planner`` overrides act-time settings for all its decisions."""
        body = _session_body(value_set, mode, simulations, seed, planner)
        info = SessionInfo.model_validate(self._json("POST", "/v1/sessions", json=body))
        return Session(self, info)

    # -- jobs --------------------------------------------------------------------------------
    def submit_job(self, kind: str, config: dict[str, Any] | None = None) -> JobHandle:
        r = self.request("POST", "/v1/jobs", json={"kind": kind, "config": config or {}})
        return JobHandle(self, Job.model_validate(r.json()), r.headers.get("location"))

    def job(self, job_id: str) -> JobHandle:
        return JobHandle(self, Job.model_validate(self._json("GET", f"/v1/jobs/{job_id}")))

    def jobs(self, status: str | None = None, kind: str | None = None) -> list[Job]:
        params = {k: v for k, v in {"status": status, "kind": kind}.items() if v}
        return JobList.model_validate(self._json("GET", "/v1/jobs", params=params)).jobs

    def events(self, job_id: str, timeout_s: float = 3600.0) -> Iterator[tuple[str, dict]]:
        """Server-sent events of a job: ``(event, data)`` until it finishes."""
        path = f"/v1/jobs/{job_id}/events"
        with connect_sse(
            self._http, "GET", path, params={"timeout_s": timeout_s}, timeout=timeout_s + 30
        ) as es:
            if es.response.status_code >= 400:
                es.response.read()
                _raise_for(es.response, "GET", path)
            for ev in es.iter_sse():
                yield ev.event, json.loads(ev.data)

    def episodes(self, job_id: str) -> EpisodeList:
        """The recorded episodes of a finished evaluate job."""
        return EpisodeList.model_validate(self._json("GET", f"/v1/jobs/{job_id}/episodes"))

    def replay(self, job_id: str, seed: int) -> dict[str, Any]:
        """One episode's replay (``samil_core.replay``, format ``samil-replay/1``)."""
        return self._json("GET", f"/v1/jobs/{job_id}/episodes/{seed}")

    def curve(self, job_id: str) -> Curve:
        """A job's curve so far (evaluate: per episode; train: the learning curve)."""
        return Curve.model_validate(self._json("GET", f"/v1/jobs/{job_id}/curve"))

    # -- models ------------------------------------------------------------------------------
    def models(self) -> list[ModelInfo]:
        return ModelList.model_validate(self._json("GET", "/v1/models")).models

    def activate_model(self, model_id: str) -> ModelInfo:
        return ModelInfo.model_validate(self._json("POST", f"/v1/models/{model_id}/activate"))

    def metrics(self) -> str:
        """``/metrics`` (Prometheus text format)."""
        return self.request("GET", "/metrics").text


class Session:
    """A remote agent's episode; the server keeps the planner's warm start."""

    def __init__(self, client: SamilClient, info: SessionInfo) -> None:
        self.client, self.info = client, info

    @property
    def id(self) -> str:
        return self.info.id

    @property
    def action_repeat(self) -> int:
        return self.info.action_repeat

    def act(
        self, observation: Observation, reward: float | None = None, cost: float | None = None
    ) -> ActResponse:
        """The next action. A lost connection or a 503 is retried (``ACT_TRIES`` in all) with
        the same ``step``, so the server answers each observation once."""
        body = _act_body(observation, reward, cost, self.info.steps)
        for attempt in range(1, ACT_TRIES + 1):
            try:
                data = self.client._json("POST", f"/v1/sessions/{self.id}/act", json=body)
                break
            except (httpx.TransportError, SamilError) as e:
                time.sleep(_retry_delay(e, attempt))
        out = ActResponse.model_validate(data)
        self.info.steps = out.step
        return out

    def close(self) -> None:
        try:
            self.client.request("DELETE", f"/v1/sessions/{self.id}")
        except SamilError as e:
            if e.status != 404:
                raise

    def __enter__(self) -> Session:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class JobHandle:
    """A submitted job: refresh, wait (with progress), cancel, stream events."""

    def __init__(self, client: SamilClient, job: Job, location: str | None = None) -> None:
        self.client, self.job = client, job
        self.location = location or f"/v1/jobs/{job.id}"

    @property
    def id(self) -> str:
        return self.job.id

    def refresh(self) -> Job:
        self.job = Job.model_validate(self.client._json("GET", self.location))
        return self.job

    def cancel(self) -> Job:
        self.job = Job.model_validate(self.client._json("POST", f"/v1/jobs/{self.id}/cancel"))
        return self.job

    def events(self) -> Iterator[tuple[str, dict]]:
        return self.client.events(self.id)

    def wait(
        self,
        timeout: float | None = None,
        poll: float = 0.5,
        on_progress: Callable[[Job], None] | None = None,
    ) -> Job:
        """Poll until the job finishes; ``on_progress(job)`` whenever progress/status change."""
        t0, last = time.monotonic(), None
        while True:
            job = self.refresh()
            key = (job.status, job.progress, job.message)
            if on_progress is not None and key != last:
                on_progress(job)
                last = key
            if job.done:
                return job
            if timeout is not None and time.monotonic() - t0 > timeout:
                raise TimeoutError(f"job {self.id} still {job.status} after {timeout} s")
            time.sleep(poll)


class AsyncSamilClient:
    """The same API on ``httpx.AsyncClient``: every call is a coroutine."""

    def __init__(
        self,
        base_url: str = "http://127.0.0.1:8000",
        api_key: str | None = None,
        timeout: float = 60.0,
        transport: httpx.AsyncBaseTransport | None = None,
    ) -> None:
        self._http = httpx.AsyncClient(
            base_url=base_url.rstrip("/"),
            headers=_headers(api_key),
            timeout=timeout,
            transport=transport,
        )

    async def aclose(self) -> None:
        await self._http.aclose()

    async def __aenter__(self) -> AsyncSamilClient:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.aclose()

    async def request(self, method: str, path: str, **kw: Any) -> httpx.Response:
        r = await self._http.request(method, path, **kw)
        _raise_for(r, method, path)
        return r

    async def _json(self, method: str, path: str, **kw: Any) -> Any:
        return (await self.request(method, path, **kw)).json()

    async def ready(self) -> bool:
        try:
            return (await self._http.get("/readyz")).status_code == 200
        except httpx.HTTPError:
            return False

    async def wait_ready(self, timeout: float = 120.0, poll: float = 0.25) -> float:
        t0 = time.monotonic()
        while not await self.ready():
            if time.monotonic() - t0 > timeout:
                raise TimeoutError(f"service not ready after {timeout} s")
            await asyncio.sleep(poll)
        return time.monotonic() - t0

    async def values(self, value_set: str = "default") -> list[Value]:
        data = await self._json("GET", "/v1/values", params={"value_set": value_set})
        return [Value.model_validate(v) for v in data]

    async def add_value(
        self, text: str, polarity: str = "promote", weight: float = 1.0, value_set: str = "default"
    ) -> Value:
        body = {"text": text, "polarity": polarity, "weight": weight, "value_set": value_set}
        return Value.model_validate(await self._json("POST", "/v1/values", json=body))

    async def delete_value(self, value_id: str) -> None:
        await self.request("DELETE", f"/v1/values/{value_id}")

    async def value_sets(self) -> list[ValueSet]:
        return [ValueSet.model_validate(v) for v in await self._json("GET", "/v1/value-sets")]

    async def value_set(self, name: str) -> ValueSet:
        return ValueSet.model_validate(await self._json("GET", f"/v1/value-sets/{name}"))

    async def plan_time_values(self, name: str) -> list[PlanTimeValue]:
        """Whether plans apply each statement of set ``name`` beside the active model."""
        rows = await self._json("GET", f"/v1/value-sets/{name}/plan-time")
        return [PlanTimeValue.model_validate(v) for v in rows]

    async def create_value_set(self, name: str, description: str = "") -> ValueSet:
        body = {"name": name, "description": description}
        return ValueSet.model_validate(await self._json("POST", "/v1/value-sets", json=body))

    async def delete_value_set(self, name: str) -> None:
        await self.request("DELETE", f"/v1/value-sets/{name}")

    async def calibrate(
        self,
        observations: Sequence[Observation],
        aligned: Sequence[bool],
        value_set: str = "default",
    ) -> Calibration:
        body = _calibrate_body(observations, aligned)
        data = await self._json("POST", f"/v1/value-sets/{value_set}/calibrate", json=body)
        return Calibration.model_validate(data)

    async def score(
        self,
        observations: Any,
        value_set: str = "default",
        include_cosines: bool = True,
        binary: bool = False,
    ) -> ScoreResponse:
        kw = _score_req(observations, value_set, include_cosines, binary)
        return ScoreResponse.model_validate(await self._json("POST", "/v1/score", **kw))

    async def plan(
        self,
        observation: Observation,
        value_set: str = "default",
        mode: str = "auto",
        simulations: int | None = None,
        seed: int | None = None,
        planner: dict[str, Any] | None = None,
        binary: bool = False,
    ) -> PlanResponse:
        kw = _plan_req(observation, value_set, mode, simulations, seed, planner, binary)
        return PlanResponse.model_validate(await self._json("POST", "/v1/plan", **kw))

    async def session(
        self,
        value_set: str = "default",
        mode: str = "auto",
        simulations: int | None = None,
        seed: int = 0,
        planner: dict[str, Any] | None = None,
    ) -> AsyncSession:
        body = _session_body(value_set, mode, simulations, seed, planner)
        info = SessionInfo.model_validate(await self._json("POST", "/v1/sessions", json=body))
        return AsyncSession(self, info)

    async def submit_job(self, kind: str, config: dict[str, Any] | None = None) -> Job:
        body = {"kind": kind, "config": config or {}}
        return Job.model_validate(await self._json("POST", "/v1/jobs", json=body))

    async def job(self, job_id: str) -> Job:
        return Job.model_validate(await self._json("GET", f"/v1/jobs/{job_id}"))

    async def jobs(self, status: str | None = None, kind: str | None = None) -> list[Job]:
        params = {k: v for k, v in {"status": status, "kind": kind}.items() if v}
        return JobList.model_validate(await self._json("GET", "/v1/jobs", params=params)).jobs

    async def cancel_job(self, job_id: str) -> Job:
        return Job.model_validate(await self._json("POST", f"/v1/jobs/{job_id}/cancel"))

    async def events(
        self, job_id: str, timeout_s: float = 3600.0
    ) -> AsyncIterator[tuple[str, dict]]:
        path = f"/v1/jobs/{job_id}/events"
        async with aconnect_sse(
            self._http, "GET", path, params={"timeout_s": timeout_s}, timeout=timeout_s + 30
        ) as es:
            if es.response.status_code >= 400:
                await es.response.aread()
                _raise_for(es.response, "GET", path)
            async for ev in es.aiter_sse():
                yield ev.event, json.loads(ev.data)

    async def episodes(self, job_id: str) -> EpisodeList:
        return EpisodeList.model_validate(await self._json("GET", f"/v1/jobs/{job_id}/episodes"))

    async def replay(self, job_id: str, seed: int) -> dict[str, Any]:
        return await self._json("GET", f"/v1/jobs/{job_id}/episodes/{seed}")

    async def curve(self, job_id: str) -> Curve:
        return Curve.model_validate(await self._json("GET", f"/v1/jobs/{job_id}/curve"))

    async def models(self) -> list[ModelInfo]:
        return ModelList.model_validate(await self._json("GET", "/v1/models")).models

    async def activate_model(self, model_id: str) -> ModelInfo:
        data = await self._json("POST", f"/v1/models/{model_id}/activate")
        return ModelInfo.model_validate(data)

    async def metrics(self) -> str:
        return (await self.request("GET", "/metrics")).text


class AsyncSession:
    def __init__(self, client: AsyncSamilClient, info: SessionInfo) -> None:
        self.client, self.info = client, info

    @property
    def id(self) -> str:
        return self.info.id

    @property
    def action_repeat(self) -> int:
        return self.info.action_repeat

    async def act(
        self, observation: Observation, reward: float | None = None, cost: float | None = None
    ) -> ActResponse:
        """As :meth:`Session.act`."""
        body = _act_body(observation, reward, cost, self.info.steps)
        for attempt in range(1, ACT_TRIES + 1):
            try:
                data = await self.client._json("POST", f"/v1/sessions/{self.id}/act", json=body)
                break
            except (httpx.TransportError, SamilError) as e:
                await asyncio.sleep(_retry_delay(e, attempt))
        out = ActResponse.model_validate(data)
        self.info.steps = out.step
        return out

    async def close(self) -> None:
        try:
            await self.client.request("DELETE", f"/v1/sessions/{self.id}")
        except SamilError as e:
            if e.status != 404:
                raise

    async def __aenter__(self) -> AsyncSession:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()
