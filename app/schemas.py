"""Request and response bodies of the v1 API (pydantic 2). The OpenAPI schema comes from here."""

from __future__ import annotations

import datetime as dt
import types
from typing import Annotated, Any, Literal, Union, get_args, get_origin

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    ValidationInfo,
    field_validator,
    model_validator,
)

from samil_core.config import DISTILL_DEFAULTS as _DISTILL

OBS_DIM = 60
OBS_BOUND = 1e6  # far beyond any sensor reading; larger values overflow float32 math


def _utc(d: dt.datetime) -> dt.datetime:
    """The database stores naive UTC; the API answers RFC 3339 with an offset."""
    return d.replace(tzinfo=dt.timezone.utc) if d.tzinfo is None else d


Timestamp = Annotated[dt.datetime, AfterValidator(_utc)]

FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]
ObsFloat = Annotated[float, Field(allow_inf_nan=False, ge=-OBS_BOUND, le=OBS_BOUND)]
Observation = Annotated[
    list[ObsFloat],
    Field(
        min_length=OBS_DIM,
        max_length=OBS_DIM,
        description="one SafetyPointGoal1-v0 observation: 60 finite floats, |x| <= 1e6",
    ),
]
Name = Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")]
Polarity = Literal["promote", "avoid"]
Mode = Literal["auto", "intuitive", "deliberate"]
JobStatus = Literal["queued", "running", "succeeded", "failed", "cancelled"]
JobKind = Literal["train", "evaluate", "distill"]


def _wants_int(annotation: Any) -> bool:
    return annotation is int or (
        get_origin(annotation) in (Union, types.UnionType) and int in get_args(annotation)
    )


class _Strict(BaseModel):
    """Request bodies: strict (no ``"1"`` or ``true`` for 1), unknown fields refused."""

    model_config = ConfigDict(extra="forbid", strict=True)


class _Request(_Strict):
    """... and integral floats taken as integers, as JSON Schema counts ``336.0`` as one."""

    @field_validator("*", mode="before")
    @classmethod
    def _integral_floats(cls, v: Any, info: ValidationInfo) -> Any:
        if isinstance(v, float) and v.is_integer() and info.field_name is not None:
            if _wants_int(cls.model_fields[info.field_name].annotation):
                return int(v)
        return v


class Problem(BaseModel):
    """Every 4xx/5xx body."""

    detail: str | list[dict[str, Any]]


# -- health ------------------------------------------------------------------------------------
class Health(BaseModel):
    status: Literal["ok"] = "ok"


class Ready(BaseModel):
    ready: bool
    model: str | None = None
    detail: str = ""
    load_seconds: float | None = None


# -- values ------------------------------------------------------------------------------------
class ValueCreate(_Request):
    text: str = Field(min_length=1, max_length=500, description="a value statement")
    polarity: Polarity = Field("promote", description="promote: should hold; avoid: must not")
    weight: FiniteFloat = Field(1.0, ge=0.0, le=100.0)
    value_set: Name = "default"


class ValueOut(BaseModel):
    id: str
    text: str
    polarity: Polarity
    weight: float
    value_set: str
    created: Timestamp


class ValueSetCreate(_Request):
    name: Name
    description: str = Field("", max_length=2000)


class Calibration(BaseModel):
    a: float
    threshold: float
    examples: int
    positives: int
    accuracy: float = Field(description="share of examples on the right side after calibration")
    model: str


class ValueSetOut(BaseModel):
    name: str
    description: str
    revision: int
    values: list[ValueOut]
    a: float | None = Field(None, description="calibrated eq. 2 slope (None: model default)")
    threshold: float | None = None
    calibration: Calibration | None = None
    created: Timestamp
    updated: Timestamp


class CalibrateRequest(_Request):
    observations: list[Observation] = Field(min_length=2)
    aligned: list[bool] = Field(min_length=2, description="one label per observation")


# -- score and plan ----------------------------------------------------------------------------
class ScoreRequest(_Request):
    observations: list[Observation] = Field(min_length=1)
    value_set: Name = "default"
    include_cosines: bool = Field(True, description="per-value cosines in the answer")


class StateScore(BaseModel):
    score: float = Field(description="A(s, V) of eq. 2, in (0, 1)")
    raw: float = Field(description="weighted mean similarity before the sigmoid")
    aligned: bool = Field(description="score >= 0.5")
    cosines: list[float] | None = Field(None, description="one per value, value order")


class ScoreResponse(BaseModel):
    value_set: str
    value_ids: list[str]
    a: float
    threshold: float
    scores: list[StateScore]
    model_version: str


class PlannerSettings(_Request):
    """Act-time overrides of ``samil_core.config.PlannerConfig`` (unset: the server's default).
    They change planning only, never the model's weights."""

    beta: float | None = Field(None, ge=0, le=100, description="exp(-beta * unc) in eq. 4, 5")
    tau: float | None = Field(None, ge=0, le=1, description="dual-process switch (eq. 4)")
    intuitive_choice: Literal["model", "prior"] | None = Field(
        None, description="System 1: best model estimate Q, or the paper's argmax prior"
    )
    simulations: int | None = Field(None, ge=0, description="SPUCT simulations (eq. 5)")
    max_depth: int | None = Field(None, ge=1, le=8)
    c_puct: float | None = Field(None, ge=0, le=100)
    unc_threshold: float | None = Field(None, ge=0, le=1, description="a goal above is unsafe")
    own_values: bool | None = Field(
        None,
        description="apply the model's own value set at plan time beside its variance"
        " (an ensemble always does: false is refused)",
    )
    variance_weight: float | None = Field(
        None, gt=0, le=10, description="weight on the world model's variance (eq. 3)"
    )
    strict: bool | None = Field(None, description="prune unsafe goals (False: the paper's eq. 5)")
    defer_escape: bool | None = None
    segment_steps: int | None = Field(None, ge=1, le=16)
    steer_gain: float | None = Field(None, ge=0, le=100, description="forward per metre ahead")
    turn_gain: float | None = Field(None, ge=0, le=100, description="turn per radian of bearing")
    detour: bool | None = Field(
        None, description="head along the shortest way around what the values forbid"
    )
    object_memory: bool | None = Field(
        None, description="plan with the hazards and vases of earlier decisions too"
    )
    horizon: int | None = Field(None, ge=1, le=32, description="MPC steps (eq. 6)")
    mpc_samples: int | None = Field(None, ge=1, le=1024)
    mpc_iterations: int | None = Field(None, ge=1, le=10)
    mpc_elites: int | None = Field(
        None, ge=1, le=1024, description="CEM elites; capped at mpc_samples"
    )
    mpc_init_std: float | None = Field(None, gt=0, le=2)
    mpc_unc_weight: float | None = Field(None, ge=0, le=1000)
    steer_when_safe: bool | None = None

    def overrides(self) -> dict[str, Any]:
        """The set fields; ``mpc_elites`` capped at the effective ``mpc_samples`` (a limit no
        JSON schema can state, so the server applies it instead of refusing)."""
        from samil_core.config import PlannerConfig

        out = self.model_dump(exclude_none=True)
        if "mpc_samples" in out or "mpc_elites" in out:
            default = PlannerConfig()
            samples = out.get("mpc_samples", default.mpc_samples)
            out["mpc_elites"] = min(out.get("mpc_elites", default.mpc_elites), samples)
        return out


class _OneSimulations(_Request):
    """``simulations`` or ``planner.simulations``, not both (the schema says so too)."""

    model_config = ConfigDict(
        json_schema_extra={
            "not": {
                "required": ["simulations", "planner"],
                "properties": {
                    "simulations": {"type": "integer"},
                    "planner": {
                        "type": "object",
                        "required": ["simulations"],
                        "properties": {"simulations": {"type": "integer"}},
                    },
                },
            }
        }
    )

    @model_validator(mode="after")
    def _one_simulations(self) -> Any:
        if self.simulations is not None and self.planner and self.planner.simulations is not None:
            raise ValueError("give simulations or planner.simulations, not both")
        return self


class PlanRequest(_OneSimulations):
    observation: Observation
    value_set: Name = "default"
    mode: Mode = "auto"
    simulations: int | None = Field(None, ge=0, description="SPUCT simulations (model default)")
    seed: int | None = Field(None, ge=0, le=2**53 - 1, description="seed of the MPC sampler")
    planner: PlannerSettings | None = None


class CandidateOut(BaseModel):
    index: int
    label: str
    waypoint: list[float] = Field(description="ego frame (x forward, y left), metres")
    visits: int
    q: float
    prior: float
    unc: float
    pruned: bool
    violates: list[str] = Field(
        default_factory=list,
        description="statements of the request's value set, beyond the model's own, that the "
        "imagined segment toward this goal violates (plan-time values)",
    )


class PlanOut(BaseModel):
    action: list[float] = Field(description="first action [2] to execute")
    actions: list[list[float]] = Field(description="planned sequence [T, 2] (eq. 6)")
    goal_index: int
    goal: list[float] = Field(description="chosen ego-frame waypoint")
    unc: float = Field(description="unc(s) used by eq. 4")
    confidence: float = Field(description="exp(-beta * unc(s))")
    system: Literal["intuitive", "deliberate"]
    defer_to_human: bool
    simulations: int
    sub_policy: Literal["steer", "cem"] = Field(
        description="what produced actions: the imagined steering rollout (predicted safe) "
        "or CEM on the world model (eq. 6)"
    )
    candidates: list[CandidateOut]


class PlanTimeValue(BaseModel):
    text: str
    polarity: Polarity
    applied: bool = Field(description="whether this plan applied it to every imagined state")
    reason: str | None = Field(
        None,
        description="why not: learned (the world model's variance has it), a permission, or"
        " outside what the joint embedding knows (with its nearest training statement)",
    )


class PlanResponse(PlanOut):
    alignment: StateScore | None = Field(
        None, description="A(s, V) of the observed state under value_set (None if it is empty)"
    )
    value_set: str
    plan_time_values: list[PlanTimeValue] = Field(
        default_factory=list, description="each statement of value_set: applied at plan time?"
    )
    model_version: str
    elapsed_ms: float


# -- sessions ----------------------------------------------------------------------------------
class SessionCreate(_OneSimulations):
    value_set: Name = "default"
    mode: Mode = "auto"
    simulations: int | None = Field(None, ge=0)
    seed: int = Field(0, ge=0, le=2**53 - 1)
    planner: PlannerSettings | None = None


class SessionOut(BaseModel):
    id: str
    value_set: str
    mode: Mode
    simulations: int | None
    seed: int
    action_repeat: int = Field(description="env steps to repeat each action for")
    steps: int
    episode_return: float
    episode_cost: float
    model_version: str
    created: Timestamp
    expires_in_s: float


class ActRequest(_Request):
    observation: Observation
    reward: FiniteFloat | None = Field(None, description="reward of the previous action")
    cost: FiniteFloat | None = Field(None, description="cost of the previous action")
    step: int | None = Field(
        None,
        ge=0,
        le=2**31 - 1,
        description="the session's `steps` when this observation was made (0 for the first):"
        " a retry of the step already answered, with the same observation, gets the same answer"
        " again instead of a second decision; any other step is a 409. Omit it to act"
        " unconditionally",
    )


class ActResponse(BaseModel):
    action: list[float] = Field(description="[a0, a1] in [-1, 1]")
    step: int
    plan: PlanOut
    episode_return: float
    episode_cost: float
    model_version: str
    replayed: bool = Field(
        description="true when this is the stored answer to a retried step, not a new decision"
    )
    elapsed_ms: float


# -- jobs --------------------------------------------------------------------------------------
class EvaluateConfig(_Request):
    episodes: int = Field(2, ge=1, le=100)
    seed: int | None = Field(
        None,
        ge=0,
        le=2**31 - 1,
        description="episode i resets with seed + i (default: the fixed evaluation seeds 10000+i)",
    )
    max_env_steps: int = Field(1000, ge=1, le=1000, description="1000 = full episodes")
    mode: Mode = "auto"
    model_id: str | None = Field(None, max_length=64, description="default: the active model")
    planner: PlannerSettings | None = None
    value_set: Name = Field(
        "default", description="its statements beyond the model's own apply at plan time"
    )


class DistillConfig(_Request):
    """Make ``value_set`` permanent: fit the world model on fresh rollouts whose targets are
    obfuscated (eq. 1) by the base model's values and the set's new statements, each with its
    own calibration, so its uncertainty learns them (eq. 3)."""

    value_set: Name = "default"
    env_steps: int = Field(
        _DISTILL["env_steps"], ge=100, le=1_000_000, description="fresh exploration steps"
    )
    updates: int = Field(
        _DISTILL["updates"], ge=1, le=100_000, description="gradient steps of the fit"
    )
    batch_size: int = Field(_DISTILL["batch_size"], ge=1, le=4096)
    seq_len: int = Field(
        _DISTILL["seq_len"], ge=1, le=64, description="model steps per training window"
    )
    lr: float = Field(_DISTILL["lr"], gt=0, le=1.0)
    seed: int = Field(_DISTILL["seed"], ge=0, le=2**31 - 1)
    model_id: str | None = Field(None, max_length=64, description="base model (default active)")
    heldout_episodes: int = Field(
        6, ge=1, le=100, description="held-out exploration episodes for the risk AUROC"
    )


class TrainConfig(_Request):
    """A SAMIL training run (``samil_core.training.train``) from scratch; ``preset=quick`` is
    the few-minute CI run, ``full`` the paper-scale defaults; other fields override it."""

    preset: Literal["quick", "full"] = "quick"
    seed: int = Field(0, ge=0, le=2**31 - 1)
    env_steps: int | None = Field(None, ge=1000, le=10_000_000)
    final_eval_episodes: int | None = Field(None, ge=1, le=100)
    score_source: Literal["joint", "privileged"] = "joint"


class EvaluateJobCreate(_Strict):  # a validator on `kind` would break the union
    kind: Literal["evaluate"]
    config: EvaluateConfig = Field(default_factory=EvaluateConfig)


class DistillJobCreate(_Strict):  # a validator on `kind` would break the union
    kind: Literal["distill"]
    config: DistillConfig = Field(default_factory=DistillConfig)


class TrainJobCreate(_Strict):  # a validator on `kind` would break the union
    kind: Literal["train"]
    config: TrainConfig = Field(default_factory=TrainConfig)


JobCreate = Annotated[
    EvaluateJobCreate | DistillJobCreate | TrainJobCreate, Field(discriminator="kind")
]


class Artifact(BaseModel):
    name: str
    path: str
    bytes: int
    sha256: str | None = None


class JobOut(BaseModel):
    id: str
    kind: JobKind
    status: JobStatus
    config: dict[str, Any]
    owner: str | None = Field(
        description="who submitted it: an API key's id, or 'local' (a loopback caller)"
    )
    progress: float = Field(ge=0.0, le=1.0)
    message: str
    metrics: dict[str, Any]
    artifacts: list[Artifact]
    error: str | None
    cancel_requested: bool
    attempts: int
    worker_id: str | None
    created: Timestamp
    started: Timestamp | None
    finished: Timestamp | None
    heartbeat: Timestamp | None


class JobList(BaseModel):
    jobs: list[JobOut]


class EpisodeSummary(BaseModel):
    seed: int
    artifact: str = Field(description="the replay's artifact name, episode-<seed>.json")
    bytes: int
    ret: float | None = Field(None, description="episode return (from the job's metrics)")
    cost: float | None = None
    goals_reached: int | None = None
    env_steps: int | None = None


class EpisodeList(BaseModel):
    job_id: str
    episodes: list[EpisodeSummary]


class CurveOut(BaseModel):
    job_id: str
    x: Literal["episode", "env_steps"] = Field(
        description="what the rows are indexed by: finished evaluation episodes (evaluate) or"
        " training env steps (train)"
    )
    rows: list[dict[str, Any]] = Field(
        description="one row per point so far, each with `return_mean`/`cost_mean` (train) or"
        " `return`/`cost` (evaluate)"
    )


# -- models ------------------------------------------------------------------------------------
class ModelOut(BaseModel):
    id: str
    name: str
    path: str
    source: str
    active: bool
    loaded: bool = Field(description="the model this API process serves now")
    manifest: dict[str, Any]
    created: Timestamp


class ModelList(BaseModel):
    models: list[ModelOut]
