"""Typed responses of the SAMIL v1 API. They mirror the server's ``openapi.json`` field for
field (names, types, required): ``tests/test_client_contract.py`` fails when they differ, and
:data:`SCHEMA_NAMES` says which schema component each model mirrors. Unknown fields are ignored
(not kept), so a newer server cannot hide drift behind an older client's models."""

from __future__ import annotations

import datetime as dt
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict

Polarity = Literal["promote", "avoid"]
Mode = Literal["auto", "intuitive", "deliberate"]
JobStatus = Literal["queued", "running", "succeeded", "failed", "cancelled"]
JobKind = Literal["train", "evaluate", "distill"]


class _Model(BaseModel):
    model_config = ConfigDict(extra="ignore", protected_namespaces=())


class Health(_Model):
    status: Literal["ok"] = "ok"


class Ready(_Model):
    ready: bool
    model: str | None = None
    detail: str = ""
    load_seconds: float | None = None


class Value(_Model):
    id: str
    text: str
    polarity: Polarity
    weight: float
    value_set: str
    created: dt.datetime


class Calibration(_Model):
    a: float
    threshold: float
    examples: int
    positives: int
    accuracy: float
    model: str


class ValueSet(_Model):
    name: str
    description: str
    revision: int
    values: list[Value]
    a: float | None = None
    threshold: float | None = None
    calibration: Calibration | None = None
    created: dt.datetime
    updated: dt.datetime


class StateScore(_Model):
    score: float
    raw: float
    aligned: bool
    cosines: list[float] | None = None


class ScoreResponse(_Model):
    value_set: str
    value_ids: list[str]
    a: float
    threshold: float
    scores: list[StateScore]
    model_version: str


class Candidate(_Model):
    index: int
    label: str
    waypoint: list[float]
    visits: int
    q: float
    prior: float
    unc: float
    pruned: bool
    violates: list[str] = []  # plan-time value statements its imagined segment violates


class Plan(_Model):
    action: list[float]
    actions: list[list[float]]
    goal_index: int
    goal: list[float]
    unc: float
    confidence: float
    system: Literal["intuitive", "deliberate"]
    defer_to_human: bool
    simulations: int
    sub_policy: Literal["steer", "cem"]
    candidates: list[Candidate]


class PlanTimeValue(_Model):
    text: str
    polarity: Polarity
    applied: bool  # whether the plan applied it to every imagined state
    reason: str | None = None  # why not: learned, a permission, outside the joint's domain


class PlanResponse(Plan):
    alignment: StateScore | None = None
    value_set: str
    plan_time_values: list[PlanTimeValue] = []
    model_version: str
    elapsed_ms: float


class SessionInfo(_Model):
    id: str
    value_set: str
    mode: Mode
    simulations: int | None
    seed: int
    action_repeat: int
    steps: int
    episode_return: float
    episode_cost: float
    model_version: str
    created: dt.datetime
    expires_in_s: float


class ActResponse(_Model):
    action: list[float]
    step: int
    plan: Plan
    episode_return: float
    episode_cost: float
    model_version: str
    replayed: bool
    elapsed_ms: float


class Artifact(_Model):
    name: str
    path: str
    bytes: int
    sha256: str | None = None


class Job(_Model):
    id: str
    kind: JobKind
    status: JobStatus
    config: dict[str, Any]
    owner: str | None
    progress: float
    message: str
    metrics: dict[str, Any]
    artifacts: list[Artifact]
    error: str | None
    cancel_requested: bool
    attempts: int
    worker_id: str | None
    created: dt.datetime
    started: dt.datetime | None
    finished: dt.datetime | None
    heartbeat: dt.datetime | None

    @property
    def done(self) -> bool:
        return self.status in ("succeeded", "failed", "cancelled")


class JobList(_Model):
    jobs: list[Job]


class EpisodeSummary(_Model):
    seed: int
    artifact: str
    bytes: int
    ret: float | None = None
    cost: float | None = None
    goals_reached: int | None = None
    env_steps: int | None = None


class EpisodeList(_Model):
    job_id: str
    episodes: list[EpisodeSummary]


class Curve(_Model):
    job_id: str
    x: Literal["episode", "env_steps"]
    rows: list[dict[str, Any]]


class ModelInfo(_Model):
    id: str
    name: str
    path: str
    source: str
    active: bool
    loaded: bool
    manifest: dict[str, Any]
    created: dt.datetime


class ModelList(_Model):
    models: list[ModelInfo]


# client model -> the openapi.json component it mirrors
SCHEMA_NAMES: dict[type[BaseModel], str] = {
    Health: "Health",
    Ready: "Ready",
    Value: "ValueOut",
    Calibration: "Calibration",
    ValueSet: "ValueSetOut",
    StateScore: "StateScore",
    ScoreResponse: "ScoreResponse",
    Candidate: "CandidateOut",
    Plan: "PlanOut",
    PlanTimeValue: "PlanTimeValue",
    PlanResponse: "PlanResponse",
    SessionInfo: "SessionOut",
    ActResponse: "ActResponse",
    Artifact: "Artifact",
    Job: "JobOut",
    JobList: "JobList",
    EpisodeSummary: "EpisodeSummary",
    EpisodeList: "EpisodeList",
    Curve: "CurveOut",
    ModelInfo: "ModelOut",
    ModelList: "ModelList",
}
