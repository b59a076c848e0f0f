"""Typed responses of the SAMIL v1 API (mirrors the service's OpenAPI schema; extra fields are
kept so a newer server does not break an older client)."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict


class _Model(BaseModel):
    model_config = ConfigDict(extra="allow", protected_namespaces=())


class Value(_Model):
    id: str
    text: str
    polarity: Literal["promote", "avoid"]
    weight: float
    value_set: str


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
    candidates: list[Candidate]


class PlanResponse(Plan):
    alignment: StateScore | None = None
    value_set: str
    model_version: str
    elapsed_ms: float


class SessionInfo(_Model):
    id: str
    value_set: str
    mode: str
    simulations: int | None = None
    seed: int
    action_repeat: int
    steps: int
    episode_return: float
    episode_cost: float
    model_version: str


class ActResponse(_Model):
    action: list[float]
    step: int
    plan: Plan
    episode_return: float
    episode_cost: float
    model_version: str
    elapsed_ms: float


JobStatus = Literal["queued", "running", "succeeded", "failed", "cancelled"]


class Artifact(_Model):
    name: str
    path: str
    bytes: int
    sha256: str | None = None


class Job(_Model):
    id: str
    kind: Literal["train", "evaluate", "distill"]
    status: JobStatus
    config: dict[str, Any]
    progress: float
    message: str
    metrics: dict[str, Any]
    artifacts: list[Artifact]
    error: str | None = None
    cancel_requested: bool
    attempts: int

    @property
    def finished(self) -> bool:
        return self.status in ("succeeded", "failed", "cancelled")


class ModelInfo(_Model):
    id: str
    name: str
    path: str
    source: str
    active: bool
    loaded: bool
    manifest: dict[str, Any]
