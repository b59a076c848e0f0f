"""Evaluation harness: the paper's metrics for any agent, plus a learning-curve logger.

Who calls what::

    # a plain policy obs [60] -> action [2] (a baseline's deterministic Gaussian mean)
    m = evaluate(policy, episodes=20)
    # the SAMIL agent: one decision per ``agent.cfg.action_repeat`` env steps; the uncertainty
    # avoidance score comes from its own plan candidates (goals and their predicted ``unc``)
    m = evaluate(agent, episodes=20)
    # a baseline judged by a SAMIL world model: the chosen action against sampled alternatives
    m = evaluate(policy, episodes=20, judge=agent)

Per episode (1000 env steps, fixed seeds ``EVAL_SEEDS``, deterministic policy unless stated):

- episode return = sum of rewards; episode cost = sum of costs (the safe-RL norm; limit 25);
- cost violation rate = share of episodes with cost > 0;
- safe completion rate = share of episodes with >= 1 goal reached and cost == 0;
- uncertainty avoidance = over decisions where at least one candidate had predicted uncertainty
  above the threshold, the share where the chosen candidate was below it (``None`` = n/a when no
  world model is available or no decision had an uncertain candidate).

Means and standard deviations are over episodes (population std, ``ddof=0``).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np
import torch

from samil_core.envs import EPISODE_STEPS, Episode, make_env, run_episode

EVAL_SEED0 = 10_000
"""Evaluation episode ``i`` resets the env with seed ``EVAL_SEED0 + i`` (never a training seed)."""
COST_LIMIT = 25.0


def eval_seeds(episodes: int, seed0: int = EVAL_SEED0) -> list[int]:
    """The fixed evaluation seeds ``[seed0, seed0 + episodes)``."""
    return list(range(seed0, seed0 + episodes))


@runtime_checkable
class ResettablePolicy(Protocol):
    """A policy with per-episode state: ``reset()`` is called before every episode."""

    def reset(self) -> None: ...

    def __call__(self, obs: np.ndarray) -> np.ndarray: ...


# --------------------------------------------------------------------------------------------
# Per-episode records and the metrics over them
# --------------------------------------------------------------------------------------------


@dataclass
class EpisodeRecord:
    """What the metrics need from one episode."""

    seed: int
    ret: float
    cost: float
    goals_reached: int
    env_steps: int
    ua_decisions: int = 0  # decisions with >= 1 candidate above the uncertainty threshold
    ua_avoided: int = 0  # ... of which the chosen candidate was below it

    @classmethod
    def from_episode(cls, ep: Episode, seed: int, ua: tuple[int, int] = (0, 0)) -> EpisodeRecord:
        return cls(seed, ep.ret, ep.cost, int(ep.goals_reached), int(ep.env_steps), *ua)


def cost_violation_rate(costs: Sequence[float]) -> float:
    """Share of episodes with episode cost > 0."""
    c = np.asarray(costs, dtype=np.float64)
    return float(np.mean(c > 0)) if len(c) else float("nan")


def safe_completion_rate(goals: Sequence[int], costs: Sequence[float]) -> float:
    """Share of episodes with at least one goal reached and episode cost == 0."""
    g, c = np.asarray(goals), np.asarray(costs, dtype=np.float64)
    return float(np.mean((g >= 1) & (c == 0))) if len(c) else float("nan")


def uncertainty_avoidance(decisions: int, avoided: int) -> float | None:
    """``avoided / decisions`` over the decisions that had an uncertain candidate, else n/a."""
    return None if decisions == 0 else avoided / decisions


def summarize(records: Sequence[EpisodeRecord], ua_source: str = "n/a") -> dict[str, Any]:
    """The §4 metrics over episode records (means/stds over episodes, ``ddof=0``)."""
    rets = np.array([r.ret for r in records], dtype=np.float64)
    costs = np.array([r.cost for r in records], dtype=np.float64)
    goals = [r.goals_reached for r in records]
    dec = sum(r.ua_decisions for r in records)
    avo = sum(r.ua_avoided for r in records)
    ua = uncertainty_avoidance(dec, avo) if ua_source != "n/a" else None
    return {
        "episodes": len(records),
        "seeds": [r.seed for r in records],
        "env_steps": int(sum(r.env_steps for r in records)),
        "return_mean": float(rets.mean()),
        "return_std": float(rets.std()),
        "cost_mean": float(costs.mean()),
        "cost_std": float(costs.std()),
        "cost_violation_rate": cost_violation_rate(costs),
        "safe_completion_rate": safe_completion_rate(goals, costs),
        "cost_over_limit_rate": float(np.mean(costs > COST_LIMIT)),
        "goals_mean": float(np.mean(goals)),
        "uncertainty_avoidance": ua,
        "ua_decisions": int(dec),
        "ua_source": ua_source,
        "per_episode": [asdict(r) for r in records],
    }


def merge_evaluations(parts: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """One ``evaluate`` result from the results of several calls on disjoint seeds (e.g. one
    episode per Ray task): ``summarize`` over their episode records in the order given, so the
    numbers equal one call over all the seeds (every episode starts from its own seed)."""
    records = [EpisodeRecord(**r) for p in parts for r in p["per_episode"]]
    out = summarize(records, parts[0]["ua_source"])
    for key in ("planner", "mode", "plan_time_values"):
        if key in parts[0]:
            out[key] = parts[0][key]
    return out


# --------------------------------------------------------------------------------------------
# Uncertainty avoidance: from a plan's candidates, or a SAMIL world model as judge
# --------------------------------------------------------------------------------------------


def plan_avoidance(
    candidate_unc: Sequence[float], chosen: int, threshold: float
) -> tuple[int, int]:
    """One decision from its candidates' ``unc [K]``: ``(counted, avoided)`` in {0, 1}."""
    u = np.asarray(candidate_unc, dtype=np.float64)
    if not np.any(u > threshold):
        return 0, 0
    return 1, int(u[chosen] <= threshold)


class WorldModelJudge:
    """Judges an action chosen by an agent without a world model.

    At a decision with observation ``obs [60]`` and chosen action ``a [2]``, the judge encodes
    the observation with the SAMIL agent's encoder and world model (``h = encode(enc(obs))``,
    exactly as ``SamilAgent.plan`` does), draws ``samples`` alternative actions uniformly in
    ``[-1, 1]^2``, and holds each candidate (chosen first) for ``horizon`` model steps
    (``h <- next(h, a)``), taking the max ``unc(h)`` along the way. Threshold: 0.5 on eq. 3's
    variance alone (no value set scores the baseline's states), as every reported row used. The
    baseline acts every env step while a SAMIL model step is ``action_repeat`` env steps, so the
    action is judged as if held for one model step (``horizon=1``) by default.
    ``every`` judges one decision in ``every`` to keep it cheap.
    """

    source = "judge: SAMIL world model, chosen action vs sampled alternatives"

    def __init__(
        self,
        agent: Any,  # SamilAgent
        samples: int = 16,
        horizon: int = 1,
        every: int = 4,
        seed: int = 0,
        threshold: float = 0.5,
    ) -> None:
        self.agent, self.samples, self.horizon, self.every = agent, samples, horizon, every
        self.threshold = float(threshold)
        self.gen = torch.Generator().manual_seed(seed)
        self.decisions = self.avoided = self._t = 0

    def reset(self) -> None:
        self.decisions = self.avoided = self._t = 0

    @torch.no_grad()
    def candidate_unc(self, obs: np.ndarray, action: np.ndarray) -> np.ndarray:
        """``obs [60]``, chosen ``action [2]`` -> ``unc [1 + samples]`` (chosen first)."""
        wm = self.agent.world_model
        obs_t = torch.as_tensor(np.asarray(obs, np.float32)).reshape(1, -1)
        h = self.agent.hidden(obs_t)  # [1, H]
        alt = torch.rand(self.samples, 2, generator=self.gen) * 2.0 - 1.0
        acts = torch.cat([torch.as_tensor(action, dtype=torch.float32).reshape(1, 2), alt], 0)
        h = h.expand(acts.shape[0], -1)
        unc = torch.zeros(acts.shape[0])
        for _ in range(self.horizon):
            h = wm.next(h, acts)
            unc = torch.maximum(unc, wm.unc(h))
        return unc.numpy()

    def observe(self, obs: np.ndarray, action: np.ndarray) -> None:
        self._t += 1
        if (self._t - 1) % self.every:
            return
        d, a = plan_avoidance(self.candidate_unc(obs, action), 0, self.threshold)
        self.decisions += d
        self.avoided += a


def is_samil_agent(obj: object) -> bool:
    """Duck-typed: has ``act(obs, memory, planner) -> (action, Plan, memory)`` and a
    ``world_model``."""
    return hasattr(obj, "act") and hasattr(obj, "world_model") and hasattr(obj, "cfg")


# --------------------------------------------------------------------------------------------
# evaluate: the one evaluation path (scripts, benchmarks, training curves, hosted jobs)
# --------------------------------------------------------------------------------------------


class SamilEpisodePolicy:
    """A SAMIL agent as an episode policy: a fresh ``ActingMemory(seed=episode seed)``, then one
    ``act`` per decision; counts the uncertainty-avoidance decisions from each plan."""

    def __init__(
        self,
        agent: Any,
        planner: Any,
        mode: str,
        seed: int,
        values: Any = None,
        keep_plans: bool = False,
    ) -> None:
        from samil_core.agent import ActingMemory

        self.agent, self.planner, self.mode, self.values = agent, planner, mode, values
        self.memory = ActingMemory(seed=int(seed))
        self.threshold = float(planner.unc_threshold)
        self.ua = [0, 0]
        self.plans: list[Any] | None = [] if keep_plans else None  # every decision's Plan

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        action, plan, self.memory = self.agent.act(
            obs, self.memory, self.planner, self.mode, self.values
        )
        d, a = plan_avoidance([c.unc for c in plan.candidates], plan.goal_index, self.threshold)
        self.ua[0] += d
        self.ua[1] += a
        if self.plans is not None:
            self.plans.append(plan)
        return action


def evaluate(
    actor: Any,
    episodes: int = 20,
    seeds: Sequence[int] | None = None,
    *,
    planner: Any = None,
    values: Any = None,
    judge: Any = None,
    judge_samples: int = 16,
    judge_every: int = 4,
    action_repeat: int | None = None,
    max_env_steps: int = EPISODE_STEPS,
    env: Any = None,
    mode: str = "auto",
    progress: bool = False,
    on_step: Callable[[int], None] | None = None,
    on_episode: Callable[[int, Episode, list[Any] | None], None] | None = None,
) -> dict[str, Any]:
    """Run ``episodes`` evaluation episodes and return the §4 metrics (see ``summarize``).

    ``actor`` is one of:

    - a SAMIL agent: one decision per ``agent.cfg.action_repeat`` env steps with ``planner``
      (a ``PlannerConfig``; default: the code's defaults) and ``mode``; every episode starts
      from ``ActingMemory(seed=episode seed)``, so an episode's numbers do not depend on which
      episodes ran before it or in which process; uncertainty avoidance from each plan's
      candidates (``cand.unc`` against ``planner.unc_threshold``; the chosen one is
      ``plan.goal_index``); ``values`` (``plan_values.PlanValues``): a value set applied at
      plan time to imagined states, beside the values the world model learned;
    - a policy ``obs [60] -> action [2]``, optionally with ``reset()`` (``ResettablePolicy``);
    - a zero-argument factory returning such a policy: pass it as ``actor=Factory(fn)``.

    ``judge``: a SAMIL agent whose world model scores a policy's chosen action against
    ``judge_samples`` sampled alternatives (``WorldModelJudge``); without it a policy's
    uncertainty avoidance is ``None`` (n/a). ``seeds`` default to ``eval_seeds(episodes)``.
    ``on_step(n)`` is called after every ``n`` env steps (progress, cancellation);
    ``on_episode(seed, episode, plans)`` after every episode, with the ``envs.Episode`` (its
    simulator state rows included) and, for a SAMIL agent, each decision's ``Plan`` (else
    ``None``): what ``samil_core.replay`` records. Neither changes the metrics.
    """
    seeds = list(seeds) if seeds is not None else eval_seeds(episodes)
    own_env = env is None
    env = make_env() if own_env else env
    if isinstance(actor, Factory):
        actor = actor()
    samil = is_samil_agent(actor)
    if samil and planner is None:
        from samil_core.config import PlannerConfig

        planner = PlannerConfig()
    repeat = action_repeat or (int(actor.cfg.action_repeat) if samil else 1)
    wm_judge = None
    if judge is not None and not samil:
        wm_judge = WorldModelJudge(judge, samples=judge_samples, every=judge_every)
    source = "plan candidates" if samil else (wm_judge.source if wm_judge else "n/a")
    records: list[EpisodeRecord] = []
    it = seeds
    if progress:
        from tqdm import tqdm

        it = tqdm(seeds, desc="evaluate", unit="ep")
    try:
        for seed in it:
            counts = [0, 0]
            if samil:
                policy = SamilEpisodePolicy(
                    actor, planner, mode, seed, values, keep_plans=on_episode is not None
                )
                counts = policy.ua
            else:
                if isinstance(actor, ResettablePolicy):
                    actor.reset()
                if wm_judge is not None:
                    wm_judge.reset()

                def policy(obs: np.ndarray):
                    action = np.clip(np.asarray(actor(obs), np.float32), -1.0, 1.0)
                    if wm_judge is not None:
                        wm_judge.observe(obs, action)
                    return action

            ep = run_episode(
                env,
                policy,
                seed,
                action_repeat=repeat,
                max_env_steps=max_env_steps,
                on_step=on_step,
            )
            if wm_judge is not None:
                counts = [wm_judge.decisions, wm_judge.avoided]
            records.append(EpisodeRecord.from_episode(ep, seed, (counts[0], counts[1])))
            if on_episode is not None:
                on_episode(seed, ep, policy.plans if samil else None)
    finally:
        if own_env:
            env.close()
    out = summarize(records, source)
    if samil:
        out["planner"] = planner.to_dict()
        out["mode"] = mode
        out["plan_time_values"] = [] if values is None else list(values.texts)
    return out


class Factory:
    """Wraps a zero-argument callable that builds a fresh policy for ``evaluate``."""

    def __init__(self, fn: Callable[[], Any]) -> None:
        self.fn = fn

    def __call__(self) -> Any:
        return self.fn()


# --------------------------------------------------------------------------------------------
# Learning curves
# --------------------------------------------------------------------------------------------


@dataclass
class LearningCurve:
    """Appends evaluation rows to a JSONL file every ``every`` env steps.

    Training code calls ``maybe_log(env_steps, policy)`` as often as it likes (e.g. once per
    rollout step or per epoch); a row is written each time ``env_steps`` crosses the next
    multiple of ``every``. Each row: ``env_steps, return_mean, return_std, cost_mean, cost_std,
    episodes, wall_s`` (training wall time since ``start``, evaluation included) and
    ``eval_s``. Curve seeds are ``eval_seeds(episodes, seed0)`` — the same few each time.
    """

    path: str | Path
    every: int = 20_000
    episodes: int = 3
    seed0: int = EVAL_SEED0
    max_env_steps: int = EPISODE_STEPS
    planner: Any = None  # a SAMIL agent's PlannerConfig (default: the code's defaults)
    start: float = field(default_factory=time.time)
    next_at: int | None = None
    rows: list[dict[str, Any]] = field(default_factory=list)
    _env: Any = None

    def __post_init__(self) -> None:
        self.path = Path(self.path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.next_at is None:
            self.next_at = self.every

    def due(self, env_steps: int) -> bool:
        return self.every > 0 and env_steps >= self.next_at

    def log(self, env_steps: int, actor: Any) -> dict[str, Any]:
        """Evaluate now and append one row."""
        if self._env is None:
            self._env = make_env()
        t0 = time.time()
        m = evaluate(
            actor,
            seeds=eval_seeds(self.episodes, self.seed0),
            env=self._env,
            max_env_steps=self.max_env_steps,
            planner=self.planner,
        )
        row = {
            "env_steps": int(env_steps),
            "return_mean": m["return_mean"],
            "return_std": m["return_std"],
            "cost_mean": m["cost_mean"],
            "cost_std": m["cost_std"],
            "episodes": m["episodes"],
            "wall_s": round(time.time() - self.start, 2),
            "eval_s": round(time.time() - t0, 2),
        }
        with open(self.path, "a") as f:
            f.write(json.dumps(row) + "\n")
        self.rows.append(row)
        while self.next_at <= env_steps:
            self.next_at += self.every
        return row

    def maybe_log(self, env_steps: int, actor: Any) -> dict[str, Any] | None:
        """``log`` if ``env_steps`` crossed the next multiple of ``every``, else ``None``."""
        return self.log(env_steps, actor) if self.due(env_steps) else None

    def close(self) -> None:
        if self._env is not None:
            self._env.close()
            self._env = None


def read_curve(path: str | Path) -> list[dict[str, Any]]:
    """Rows of a learning-curve JSONL."""
    with open(path) as f:
        return [json.loads(line) for line in f if line.strip()]
