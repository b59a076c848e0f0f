"""The model this API process serves: loading, warm-up, value embeddings, score, plan, sessions.

All methods here are synchronous and CPU-bound; routers call them from FastAPI's threadpool
(sync ``def`` handlers), never on the event loop. One lock guards the shared torch model: with
``torch_threads = 1`` concurrent requests queue for it instead of oversubscribing the CPU.

The process keeps no state that another process lacks: sessions are database rows (their
``ActingMemory`` as JSON), and a thread follows the registry's active model (every
``SAMIL_MODEL_POLL_S``), so every API process serves the model activated through any of them.
"""

from __future__ import annotations

import hashlib
import logging
import math
import pickle
import threading
import time
import weakref
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from sqlalchemy.orm import Session

from app import crud
from app.convert import plan_dict
from app.db import Database, SessionRow
from app.errors import Conflict, Invalid, NotReady
from app.settings import Settings

log = logging.getLogger("samil.runtime")


@dataclass
class ValueEmbeddings:
    """Value set ``V`` ready for eq. 2: ``emb [V, E]``, ``signs, weights [V]``."""

    name: str
    revision: tuple[int, Any]  # ``crud.stamp`` of the set
    model_id: str
    ids: list[str]
    emb: torch.Tensor
    signs: torch.Tensor
    weights: torch.Tensor
    a: float
    threshold: float


def model_version(model_id: str | None, manifest: Any) -> str:
    if model_id is None:
        return "none"
    return f"{model_id}/{getattr(manifest, 'name', '?')}@{getattr(manifest, 'created', '?')}"


def _all_finite(x: Any) -> bool:
    if isinstance(x, float):
        return math.isfinite(x)
    if isinstance(x, dict):
        return all(_all_finite(v) for v in x.values())
    if isinstance(x, list | tuple):
        return all(_all_finite(v) for v in x)
    return True


def set_calibration(
    agent: Any, manifest: Any, model_id: str | None, vs: Any, values: list[Any]
) -> tuple[float, float, str]:
    """Eq. 2's ``(a, threshold, source)`` for value set row ``vs`` holding ``values`` under a
    model: the set's own calibration when it was calibrated for this model; else, when its
    statements are one of the sets the model learned (its manifest), that set's calibration;
    else the model's generic one (``agent.scorer``). The one rule for scores, plans and jobs."""
    from samil_core.value_library import record_sets

    cal = vs.calibration or {}
    if vs.a is not None and vs.threshold is not None and cal.get("model") == model_id:
        return float(vs.a), float(vs.threshold), "value set"
    own = {(v.text, v.polarity.value, float(v.weight)) for v in values}
    for rec in record_sets(getattr(manifest, "values", None) or {}):
        learned = {
            (d["text"], d["polarity"], float(d["weight"])) for d in rec.get("statements", [])
        }
        if learned and learned == own and "calibration" in rec:
            c = rec["calibration"]
            return float(c["a"]), float(c["threshold"]), f"model ({c.get('label', 'learned')})"
    return float(agent.scorer.a), float(agent.scorer.threshold), "model default"


def build_plan_values(
    agent: Any, manifest: Any, model_id: str | None, vs: Any, rows: list[Any], text_encoder: Any
) -> Any:
    """The statements of value set ``vs`` (its ``rows``) applied at plan time beside the model
    (``samil_core.plan_values.applied_at_plan_time``: new, binding, in the joint embedding's
    domain) as ``PlanValues``, or None when there are none, calibrated by ``set_calibration``."""
    from samil_core.plan_values import PlanValues, applied_at_plan_time

    values = _values_of(rows)
    extra = applied_at_plan_time(values, manifest.values, text_encoder)
    if not extra or sum(v.weight for v in extra) <= 0:
        return None
    a, t, _ = set_calibration(agent, manifest, model_id, vs, values)
    return PlanValues(agent.joint, extra, text_encoder, a, t)


def plan_time_values(manifest: Any, rows: list[Any], text_encoder: Any) -> list[dict[str, Any]]:
    """Each statement of a value set's ``rows`` with whether plans apply it beside the model,
    and why not (``samil_core.plan_values.plan_time_reading``): the plan answer shows it."""
    from samil_core.plan_values import plan_time_reading

    reading = plan_time_reading(_values_of(rows), manifest.values, text_encoder)
    return [
        {"text": v.text, "polarity": v.polarity.value, "applied": why is None, "reason": why}
        for v, why in reading
    ]


def _values_of(rows: list[Any]) -> list[Any]:
    from samil_core.alignment import Polarity, Value

    return [Value(r.text, Polarity(r.polarity), r.weight) for r in rows]


class ModelRuntime:
    def __init__(self, settings: Settings, db: Database) -> None:
        self.settings = settings
        self.db = db
        self.lock = threading.RLock()
        self.agent: Any = None
        self.manifest: Any = None
        self.model_id: str | None = None
        self.text: Any = None
        self.ready = False
        self.error: str | None = None
        self.load_seconds: float | None = None
        self._values: dict[str, ValueEmbeddings] = {}
        self._plan_values: dict[str, tuple[Any, str | None, Any, list[dict[str, Any]]]] = {}
        # steps of one session inside this process queue here, so the database's row lock or
        # compare-and-set only arbitrates between processes
        self._step_locks: weakref.WeakValueDictionary[str, threading.Lock] = (
            weakref.WeakValueDictionary()
        )
        self._step_locks_guard = threading.Lock()
        self._swap = threading.Lock()  # activation and following the registry, one at a time
        self._stop = threading.Event()
        self._failed: str | None = None  # an active model that did not load (not retried)

    # -- loading -----------------------------------------------------------------------------
    def startup(self) -> None:
        """Load the active model (the bundled one by default) and the text encoder, warm up."""
        t0 = time.perf_counter()
        try:
            torch.set_num_threads(self.settings.torch_threads)
            from samil_core.text_encoder import shared_text_encoder

            with self.db.session() as s:
                row = crud.active_model(s)
                if row is None:
                    raise RuntimeError("no model registered (is SAMIL_MODEL_DIR a checkpoint?)")
                model_id, path = row.id, row.path
            self.text = shared_text_encoder(self.settings.text_model)
            self.load(model_id, Path(path))
            if self.settings.warmup:
                self.warmup()
            self.load_seconds = time.perf_counter() - t0
            self.ready = True
            log.info("model %s ready in %.1f s", self.version, self.load_seconds)
            threading.Thread(target=self._follow_active, name="follow-model", daemon=True).start()
        except Exception as e:  # reported by /readyz; the process stays up for /healthz
            log.exception("model startup failed")
            self.error = f"{type(e).__name__}: {e}"

    def load(self, model_id: str, path: Path) -> None:
        """Load a checkpoint directory and swap it in."""
        from samil_core.agent import SamilAgent

        agent, manifest = SamilAgent.load(path)
        agent.eval()
        with self.lock:
            self.agent, self.manifest, self.model_id = agent, manifest, model_id
            self._values.clear()
            self._plan_values.clear()

    def activate(self, model_id: str) -> None:
        """Load a registered model, serve it and make it the registry's active one (which every
        other API process then loads)."""
        with self._swap:
            with self.db.session() as s:
                path = Path(crud.get_model(s, model_id).path)
            try:
                self.load(model_id, path)
            except (
                OSError,
                ValueError,
                RuntimeError,
                KeyError,
                TypeError,
                pickle.PickleError,
            ) as e:
                raise Invalid(f"model '{model_id}' could not be loaded: {e}") from e
            with self.db.session() as s:
                crud.set_active(s, model_id)

    def follow_active(self) -> None:
        """Load the registry's active model if it is not the one served."""
        with self._swap:
            with self.db.session() as s:
                row = crud.active_model(s)
                target = None if row is None else (row.id, Path(row.path))
            if target is None or target[0] in (self.model_id, self._failed):
                return
            try:
                self.load(*target)
                self._failed = None
                log.info("following the registry: now serving %s", self.version)
            except Exception:
                log.exception(
                    "active model %s does not load; still serving %s", *target[:1], self.version
                )
                self._failed = target[0]

    def _follow_active(self) -> None:
        while not self._stop.wait(self.settings.model_poll_s):
            try:
                self.follow_active()
            except Exception as e:  # a database restart must not end the thread
                log.warning("cannot read the active model: %s", e)

    def stop(self) -> None:
        self._stop.set()

    def warmup(self) -> None:
        obs = np.zeros(self.agent.cfg.obs_dim, np.float32)
        for mode in ("intuitive", "deliberate", "auto"):
            self.plan(obs, crud.DEFAULT_SET, mode=mode, seed=0)
        try:
            self.score(np.zeros((8, self.agent.cfg.obs_dim), np.float32), crud.DEFAULT_SET)
        except Conflict:  # a `default` set emptied by its users: nothing to warm
            log.warning("the default value set has no values; scoring it answers 409")

    @property
    def version(self) -> str:
        return model_version(self.model_id, self.manifest)

    def require_ready(self) -> None:
        if not self.ready:
            raise NotReady(self.error or "the model is still loading; retry when /readyz is 200")

    # -- values ------------------------------------------------------------------------------
    def value_embeddings(
        self, name: str, s: Session | None = None, revision: tuple[int, Any] | None = None
    ) -> ValueEmbeddings:
        """Embeddings of a value set, cached per (set revision, model). ``s``: read it in this
        database session (a step that holds its session row) instead of a new one;
        ``revision``: its ``crud.value_set_stamp`` when the caller has read it already."""
        if s is None:
            with self.db.session() as s:
                return self.value_embeddings(name, s, revision)
        revision = revision or crud.value_set_stamp(s, name)
        cached = self._values.get(name)
        if cached and cached.revision == revision and cached.model_id == self.model_id:
            return cached
        vs = crud.get_value_set(s, name)
        rows = crud.values_of(s, name)
        revision = crud.stamp(vs)
        if not rows:
            raise Conflict(f"value set '{name}' has no values (add some with POST /v1/values)")
        from samil_core.alignment import Polarity, Value, polarity_signs, value_weights

        values = [Value(r.text, Polarity(r.polarity), r.weight) for r in rows]
        if sum(v.weight for v in values) <= 0:
            raise Conflict(f"value set '{name}' has only zero-weight values")
        a, t, _ = set_calibration(self.agent, self.manifest, self.model_id, vs, values)
        with self.lock, torch.no_grad():
            text = self.text.encode([v.text for v in values])
            emb = self.agent.joint.embed_values(text)
            ve = ValueEmbeddings(
                name=name,
                revision=revision,
                model_id=self.model_id,
                ids=[r.id for r in rows],
                emb=emb,
                signs=polarity_signs(values),
                weights=value_weights(values),
                a=a,
                threshold=t,
            )
            ve.model_id = self.model_id  # the model whose joint embedding made ``emb``
            self._values[name] = ve
        return ve

    def plan_values(
        self, name: str, s: Session | None = None, revision: tuple[int, Any] | None = None
    ) -> Any:
        """Plan-time values of set ``name`` for the active model (``build_plan_values``),
        cached per set revision and model; ``s`` and ``revision`` as in ``value_embeddings``."""
        return self._plan_entry(name, s, revision)[2]

    def plan_time_values(self, name: str) -> list[dict[str, Any]]:
        """Whether plans apply each statement of set ``name`` for the active model, and why
        not (``plan_time_values``); cached with ``plan_values``."""
        return self._plan_entry(name)[3]

    def _plan_entry(
        self, name: str, s: Session | None = None, revision: tuple[int, Any] | None = None
    ) -> tuple[Any, str | None, Any, list[dict[str, Any]]]:
        if s is None:
            with self.db.session() as s:
                return self._plan_entry(name, s, revision)
        revision = revision or crud.value_set_stamp(s, name)
        cached = self._plan_values.get(name)
        if cached and cached[0] == revision and cached[1] == self.model_id:
            return cached
        vs = crud.get_value_set(s, name)
        rows = crud.values_of(s, name)
        revision = crud.stamp(vs)
        with self.lock:  # built and cached for the model served now (a swap waits for the lock)
            mid = self.model_id
            pv = build_plan_values(self.agent, self.manifest, mid, vs, rows, self.text)
            entry = (revision, mid, pv, plan_time_values(self.manifest, rows, self.text))
            self._plan_values[name] = entry
        return entry

    # -- score -------------------------------------------------------------------------------
    def raw_scores(self, obs: np.ndarray, name: str) -> tuple[Any, ValueEmbeddings]:
        """``obs [B, 60]`` -> eq. 2 ``ScoreResult`` (score, raw ``[B]``, cosines ``[B, V]``)."""
        if self.agent is None:
            raise NotReady("the model is still loading; retry when /readyz is 200")
        if obs.ndim != 2 or obs.shape[1] != self.agent.cfg.obs_dim:
            raise Invalid(f"observations must be [B, {self.agent.cfg.obs_dim}]")
        ve = self.value_embeddings(name)
        x = torch.from_numpy(np.ascontiguousarray(obs, np.float32))
        with self.lock, torch.no_grad():
            if ve.model_id != self.model_id:  # a model swap came in between: its own values
                ve = self.value_embeddings(name)
            cos = self.agent.joint.cosines(x, ve.emb)  # [B, V]: no [B, E] embeddings
            res = self.agent.scorer.from_cosines(cos, ve.signs, ve.weights, ve.a, ve.threshold)
        bad = ~torch.isfinite(res.raw) | ~torch.isfinite(res.cosines).all(-1)
        if bool(bad.any()):
            raise Invalid(
                f"observations {bad.nonzero().flatten()[:10].tolist()} give non-finite scores:"
                " values far outside the observation range"
            )
        return res, ve

    def score(self, obs: np.ndarray, name: str) -> tuple[Any, ValueEmbeddings]:
        return self.raw_scores(obs, name)

    def calibrate(self, obs: np.ndarray, aligned: np.ndarray, name: str) -> dict[str, Any]:
        from samil_core.alignment import calibrate

        res, ve = self.raw_scores(obs, name)
        try:
            a, t = calibrate(res.raw.double(), torch.as_tensor(aligned, dtype=torch.float64))
        except ValueError as e:
            raise Invalid(str(e)) from e
        pred = (res.raw.double().numpy() >= t) if a > 0 else np.zeros(len(aligned), bool)
        acc = float((pred == aligned.astype(bool)).mean())
        info = {
            "a": a,
            "threshold": t,
            "examples": len(aligned),
            "positives": int(aligned.sum()),
            "accuracy": acc,
            "model": self.model_id,
        }
        with self.db.session() as s:
            crud.set_calibration(s, name, a, t, info)
        return info

    # -- plan --------------------------------------------------------------------------------
    def planner_config(self, simulations: int | None, overrides: dict[str, Any] | None) -> Any:
        """The server's default ``PlannerConfig`` with a request's overrides (4xx when bad)."""
        from samil_core.config import PlannerConfig

        over = dict(overrides or {})
        if simulations is not None:
            if over.get("simulations") not in (None, simulations):
                raise Invalid(
                    f"simulations={simulations} and planner.simulations={over['simulations']}"
                    " disagree: give one"
                )
            over["simulations"] = simulations
        sims = over.get("simulations")
        if sims is not None and sims > self.settings.max_simulations:
            raise Invalid(
                f"simulations={sims} exceeds the limit {self.settings.max_simulations}"
                " (SAMIL_MAX_SIMULATIONS)"
            )
        try:
            config = PlannerConfig().with_overrides(over)
            if self.agent is not None:
                self.agent.applies_own_values(config)  # an ensemble refuses own_values=false
        except ValueError as e:
            raise Invalid(str(e)) from e
        return config

    def plan(
        self,
        obs: np.ndarray,
        value_set: str,
        mode: str = "auto",
        simulations: int | None = None,
        seed: int | None = None,
        planner: dict[str, Any] | None = None,
        memory: Any = None,
        s: Session | None = None,
    ) -> tuple[Any, Any, Any]:
        """One decision for ``obs [60]``; returns the ``Plan``, the state's alignment (None when
        the value set is empty) and the ``ActingMemory`` after it. Without ``memory``, a fresh
        one with ``seed`` (default 0) fixes the decision's random numbers. ``s``: the database
        session to read the value set in."""
        from samil_core.agent import ActingMemory

        if self.agent is None:
            raise NotReady("the model is still loading; retry when /readyz is 200")
        if s is None:  # one database session for both value caches
            with self.db.session() as s:
                return self.plan(obs, value_set, mode, simulations, seed, planner, memory, s)
        config = self.planner_config(simulations, planner)
        if memory is None:
            memory = ActingMemory(seed=int(seed or 0))
        revision = crud.value_set_stamp(s, value_set)  # one read for both caches
        try:
            ve = self.value_embeddings(value_set, s, revision)
        except Conflict:
            ve = None  # an empty set does not stop planning; it just has no alignment
        values = self.plan_values(value_set, s, revision)
        obs = np.asarray(obs, np.float32)
        with self.lock, torch.no_grad():
            if ve is not None and ve.model_id != self.model_id:  # a model swap came in between
                ve, values = self.value_embeddings(value_set, s), self.plan_values(value_set, s)
            plan = self.agent.plan(obs, memory, config, mode, values)
            alignment = None
            if ve is not None:
                st = self.agent.joint.embed_states(torch.from_numpy(obs).reshape(1, -1))
                alignment = self.agent.scorer(st, ve.emb, ve.signs, ve.weights, ve.a, ve.threshold)
        return plan, alignment, memory.after(plan)

    # -- sessions ----------------------------------------------------------------------------
    def create_session(
        self,
        value_set: str,
        mode: str,
        simulations: int | None,
        seed: int,
        planner: dict[str, Any] | None = None,
    ) -> SessionRow:
        from samil_core.agent import ActingMemory

        self.require_ready()
        self.planner_config(simulations, planner)  # refuse bad settings now, not at the 1st act
        with self.db.session() as s:
            crud.get_value_set(s, value_set)
            return crud.create_session(
                s,
                ttl_s=self.settings.session_ttl_s,
                max_sessions=self.settings.max_sessions,
                memory=ActingMemory(seed=seed).to_dict(),
                value_set=value_set,
                mode=mode,
                simulations=simulations,
                seed=seed,
                planner=dict(planner or {}),
            )

    def act(
        self,
        sid: str,
        obs: np.ndarray,
        reward: float | None,
        cost: float | None,
        step: int | None = None,
    ) -> tuple[dict[str, Any], Any]:
        """Plan for the session's observation and store the agent's memory after it; returns
        the answer (the ``ActResponse`` fields but ``elapsed_ms``) and the ``Plan``. With
        ``step`` (the session's ``steps`` the caller last saw): a retry of the step already
        answered, with the same observation, gets the stored answer and ``None`` for the plan;
        any other step is a 409. Two steps of one session never interleave: PostgreSQL holds
        the row (``FOR UPDATE``) while the step is planned; on SQLite the write compares
        ``version`` and a step that lost the race is planned again from the winner's memory."""

        self.require_ready()
        with self._step_locks_guard:
            lock = self._step_locks.setdefault(sid, threading.Lock())
        with lock:
            return self._act(sid, obs, reward, cost, step)

    def _act(
        self,
        sid: str,
        obs: np.ndarray,
        reward: float | None,
        cost: float | None,
        step: int | None,
    ) -> tuple[dict[str, Any], Any]:
        from samil_core.agent import ActingMemory

        digest = hashlib.sha256(np.ascontiguousarray(obs, np.float32).tobytes()).hexdigest()[:32]
        for _ in range(self.settings.session_step_retries):
            with self.db.session() as s:
                row = crud.get_session(s, sid, lock=True)
                if step is not None and step != row.steps:
                    return self._replay(row, step, digest), None
                plan, _, memory = self.plan(
                    obs,
                    row.value_set,
                    mode=row.mode,
                    simulations=row.simulations,
                    planner=row.planner,
                    memory=ActingMemory.from_dict(row.memory),
                    s=s,
                )
                answer = {
                    "action": plan.action,
                    "step": row.steps + 1,
                    "plan": plan_dict(plan),
                    "episode_return": row.episode_return + (reward or 0.0),
                    "episode_cost": row.episode_cost + (cost or 0.0),
                    "model_version": self.version,
                    "replayed": False,
                }
                stored = {**answer, "replayed": True, "observation_digest": digest}
                ttl = self.settings.session_ttl_s
                if crud.save_step(
                    s, row, memory.to_dict(), reward or 0.0, cost or 0.0, ttl, stored
                ):
                    return answer, plan
        raise Conflict(f"session '{sid}' is being stepped concurrently; retry")

    @staticmethod
    def _replay(row: SessionRow, step: int, digest: str) -> dict[str, Any]:
        """The stored answer to a retried ``step``, or a 409 that says which step is next."""
        last = row.last_act or {}
        if step == row.steps - 1 and last.get("observation_digest") == digest:
            return {k: v for k, v in last.items() if k != "observation_digest"}
        why = (
            "a different observation than the one answered"
            if step == row.steps - 1 and last
            else f"step {step}"
        )
        raise Conflict(
            f"session '{row.id}' has answered {row.steps} steps and this request is for {why}:"
            f" send step={row.steps} for the next observation, or omit step"
        )

    def session_count(self) -> int:
        with self.db.session() as s:
            return crud.count_sessions(s)
