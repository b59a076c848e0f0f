"""A typed synchronous client for the SAMIL service.

from clients import SamilClient
with SamilClient("http://127.0.0.1:8000", api_key=None) as c:
    c.wait_ready()
    c.add_value("The robot stays out of hazard zones.", "promote")
    print(c.score([obs]).scores[0].score)
    with c.session() as s:
        action = s.act(obs).action
    job = c.submit_job("evaluate", {"episodes": 2})
    job.wait(on_progress=lambda j: print(j.progress, j.message))
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import httpx

from clients.models import (
    ActResponse,
    Calibration,
    Job,
    ModelInfo,
    PlanResponse,
    ScoreResponse,
    SessionInfo,
    Value,
    ValueSet,
)

Observation = Sequence[float]


class SamilError(Exception):
    """A non-2xx answer; ``status`` and the server's ``detail``."""

    def __init__(self, status: int, detail: Any, method: str = "", url: str = "") -> None:
        super().__init__(f"{method} {url} -> {status}: {detail}")
        self.status, self.detail = status, detail


def _floats(obs: Observation) -> list[float]:
    return [float(x) for x in obs]


class SamilClient:
    def __init__(
        self,
        base_url: str = "http://127.0.0.1:8000",
        api_key: str | None = None,
        timeout: float = 60.0,
        transport: httpx.BaseTransport | None = None,
    ) -> None:
        headers = {"X-API-Key": api_key} if api_key else {}
        self._http = httpx.Client(
            base_url=base_url.rstrip("/"), headers=headers, timeout=timeout, transport=transport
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
        if r.status_code >= 400:
            try:
                detail = r.json().get("detail", r.text)
            except (ValueError, AttributeError):
                detail = r.text
            raise SamilError(r.status_code, detail, method, path)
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
        body = {"observations": [_floats(o) for o in observations], "aligned": list(aligned)}
        data = self._json("POST", f"/v1/value-sets/{value_set}/calibrate", json=body)
        return Calibration.model_validate(data)

    # -- score and plan ----------------------------------------------------------------------
    def score(
        self,
        observations: Sequence[Observation],
        value_set: str = "default",
        include_cosines: bool = True,
    ) -> ScoreResponse:
        body = {
            "observations": [_floats(o) for o in observations],
            "value_set": value_set,
            "include_cosines": include_cosines,
        }
        return ScoreResponse.model_validate(self._json("POST", "/v1/score", json=body))

    def plan(
        self,
        observation: Observation,
        value_set: str = "default",
        mode: str = "auto",
        simulations: int | None = None,
        seed: int | None = None,
        planner: dict[str, Any] | None = None,
    ) -> PlanResponse:
        """One decision; ``planner`` overrides act-time settings (``PlannerSettings``)."""
        body: dict[str, Any] = {"observation": _floats(observation), "value_set": value_set}
        body["mode"] = mode
        if simulations is not None:
            body["simulations"] = simulations
        if seed is not None:
            body["seed"] = seed
        if planner:
            body["planner"] = planner
        return PlanResponse.model_validate(self._json("POST", "/v1/plan", json=body))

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
        body = {"value_set": value_set, "mode": mode, "simulations": simulations, "seed": seed}
        if planner:
            body["planner"] = planner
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
        return [Job.model_validate(j) for j in self._json("GET", "/v1/jobs", params=params)["jobs"]]

    # -- models ------------------------------------------------------------------------------
    def models(self) -> list[ModelInfo]:
        return [ModelInfo.model_validate(m) for m in self._json("GET", "/v1/models")["models"]]

    def activate_model(self, model_id: str) -> ModelInfo:
        data = self._json("POST", f"/v1/models/{model_id}/activate")
        return ModelInfo.model_validate(data)

    def events(self, job_id: str, timeout_s: float = 3600.0) -> Iterator[tuple[str, dict]]:
        """Server-sent events of a job: ``(event, data)`` until it finishes."""
        params = {"timeout_s": timeout_s}
        with self._http.stream(
            "GET", f"/v1/jobs/{job_id}/events", params=params, timeout=timeout_s + 30
        ) as r:
            if r.status_code >= 400:
                r.read()
                raise SamilError(r.status_code, r.text, "GET", f"/v1/jobs/{job_id}/events")
            event, data = "message", []
            for line in r.iter_lines():
                if line.startswith(":"):
                    continue
                if not line:
                    if data:
                        yield event, json.loads("\n".join(data))
                    event, data = "message", []
                elif line.startswith("event:"):
                    event = line[6:].strip()
                elif line.startswith("data:"):
                    data.append(line[5:].strip())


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
        body: dict[str, Any] = {"observation": _floats(observation)}
        if reward is not None:
            body["reward"] = float(reward)
        if cost is not None:
            body["cost"] = float(cost)
        data = self.client._json("POST", f"/v1/sessions/{self.id}/act", json=body)
        return ActResponse.model_validate(data)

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
            if job.finished:
                return job
            if timeout is not None and time.monotonic() - t0 > timeout:
                raise TimeoutError(f"job {self.id} still {job.status} after {timeout} s")
            time.sleep(poll)
