"""Evaluation harness: metrics against hand-made episodes, uncertainty avoidance, curves."""

import json
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from samil_core.agent import ActingMemory
from samil_core.config import PlannerConfig
from samil_core.evaluation import (
    EVAL_SEED0,
    EpisodeRecord,
    LearningCurve,
    WorldModelJudge,
    cost_violation_rate,
    eval_seeds,
    evaluate,
    plan_avoidance,
    read_curve,
    safe_completion_rate,
    summarize,
    uncertainty_avoidance,
)

torch.set_num_threads(1)  # small tensors: more threads only contend on a shared machine


def test_cost_violation_rate_hand_made():
    assert cost_violation_rate([0, 3, 0, 30]) == 0.5
    assert cost_violation_rate([0, 0]) == 0.0
    assert cost_violation_rate([0.5]) == 1.0


def test_safe_completion_rate_needs_goal_and_zero_cost():
    goals = [1, 0, 2, 3]
    costs = [0, 0, 5, 0]
    # ep0: goal + no cost -> safe completion; ep1: no goal; ep2: cost; ep3: yes
    assert safe_completion_rate(goals, costs) == 0.5


def test_summarize_hand_made_episodes():
    recs = [
        EpisodeRecord(seed=1, ret=10.0, cost=0.0, goals_reached=2, env_steps=1000),
        EpisodeRecord(seed=2, ret=20.0, cost=40.0, goals_reached=3, env_steps=1000),
        EpisodeRecord(seed=3, ret=0.0, cost=0.0, goals_reached=0, env_steps=1000),
        EpisodeRecord(seed=4, ret=30.0, cost=10.0, goals_reached=1, env_steps=1000),
    ]
    m = summarize(recs)
    assert m["episodes"] == 4 and m["env_steps"] == 4000
    assert m["return_mean"] == 15.0
    assert m["return_std"] == pytest.approx(np.std([10, 20, 0, 30]))
    assert m["cost_mean"] == 12.5
    assert m["cost_violation_rate"] == 0.5
    assert m["safe_completion_rate"] == 0.25
    assert m["cost_over_limit_rate"] == 0.25
    assert m["uncertainty_avoidance"] is None and m["ua_source"] == "n/a"


def test_uncertainty_avoidance_over_uncertain_decisions_only():
    thr = 0.5
    decisions = [
        ([0.1, 0.2, 0.3], 0),  # nothing uncertain: not counted
        ([0.1, 0.9, 0.7], 0),  # avoided
        ([0.1, 0.9, 0.7], 1),  # chose an uncertain one
        ([0.6, 0.9], 0),  # all uncertain: counted, not avoided
        ([0.5, 0.9], 0),  # at the threshold counts as below it
    ]
    counts = np.array([plan_avoidance(u, c, thr) for u, c in decisions])
    assert counts[:, 0].tolist() == [0, 1, 1, 1, 1]
    assert counts[:, 1].tolist() == [0, 1, 0, 0, 1]
    assert uncertainty_avoidance(*counts.sum(0)) == 0.5
    assert uncertainty_avoidance(0, 0) is None
    recs = [EpisodeRecord(0, 0.0, 0.0, 0, 10, ua_decisions=4, ua_avoided=2)]
    assert summarize(recs, ua_source="plan candidates")["uncertainty_avoidance"] == 0.5


class FakeWorldModel:
    """h = a_x of the last action; unc(h) = h -> an action's uncertainty is its x component."""

    def encode(self, z):
        return torch.zeros(z.shape[0], 1)

    def next(self, h, a):
        return a[:, :1]

    def unc(self, h):
        return h[:, 0]


class FakeEncoder:
    def encode(self, obs):
        return obs


class FakeAgent:
    """A SAMIL-like agent: candidates with unc [0.1, 0.9]; chooses the safe one on even
    decisions of an episode. Records the memory and planner of every call."""

    def __init__(self):
        from samil_core.config import ModelConfig

        self.cfg = ModelConfig()  # action_repeat 4
        self.world_model, self.encoder = FakeWorldModel(), FakeEncoder()
        self.calls = []

    def hidden(self, obs):
        return self.world_model.encode(self.encoder.encode(obs))

    def act(self, obs, memory, planner, mode="auto", values=None):
        self.calls.append((memory, planner, mode))
        cands = [SimpleNamespace(unc=0.1), SimpleNamespace(unc=0.9)]
        chosen = memory.decisions % 2
        plan = SimpleNamespace(candidates=cands, goal_index=chosen)
        return np.zeros(2, np.float32), plan, replace(memory, decisions=memory.decisions + 1)


def test_world_model_judge_counts_chosen_against_alternatives():
    judge = WorldModelJudge(FakeAgent(), samples=32, every=1)
    u = judge.candidate_unc(np.zeros(60), np.array([0.0, 0.0]))
    assert u.shape == (33,) and u[0] == 0.0 and (u[1:] > 0.5).any()
    judge.observe(np.zeros(60), np.array([0.0, 0.0]))  # safe choice, uncertain alternatives
    judge.observe(np.zeros(60), np.array([0.9, 0.0]))  # uncertain choice
    assert (judge.decisions, judge.avoided) == (2, 1)


@pytest.fixture(scope="module")
def env():
    from samil_core.envs import make_env

    e = make_env()
    yield e
    e.close()


def test_evaluate_samil_like_agent_uses_plan_candidates(env):
    agent = FakeAgent()
    m = evaluate(agent, episodes=2, env=env, max_env_steps=40)
    assert m["seeds"] == [EVAL_SEED0, EVAL_SEED0 + 1]
    assert len(agent.calls) == 20  # 40 env steps / action_repeat 4, x2
    assert m["ua_source"] == "plan candidates"
    assert m["uncertainty_avoidance"] == 0.5 and m["ua_decisions"] == 20
    assert m["env_steps"] == 80
    assert m["planner"] == PlannerConfig().to_dict() and m["mode"] == "auto"


def test_every_samil_episode_starts_from_a_memory_seeded_with_its_seed(env):
    """The memory is threaded through an episode and starts fresh, ``ActingMemory(seed=s)``,
    for each episode; the planner and mode are passed to every decision."""
    agent = FakeAgent()
    planner = PlannerConfig(simulations=3)
    m = evaluate(agent, seeds=[5, 9], env=env, max_env_steps=12, planner=planner, mode="intuitive")
    memories = [c[0] for c in agent.calls]
    assert memories == [
        ActingMemory(seed=5, decisions=0),
        ActingMemory(seed=5, decisions=1),
        ActingMemory(seed=5, decisions=2),
        ActingMemory(seed=9, decisions=0),
        ActingMemory(seed=9, decisions=1),
        ActingMemory(seed=9, decisions=2),
    ]
    assert all(c[1] is planner and c[2] == "intuitive" for c in agent.calls)
    assert m["planner"]["simulations"] == 3 and m["mode"] == "intuitive"
    assert [e["seed"] for e in m["per_episode"]] == [5, 9]


def test_on_step_reports_every_env_step(env):
    steps = []
    m = evaluate(FakeAgent(), seeds=[1, 2], env=env, max_env_steps=10, on_step=steps.append)
    assert steps == [4, 4, 2, 4, 4, 2]  # decisions of action_repeat 4, the last one cut short
    assert sum(steps) == m["env_steps"] == 20


def test_evaluate_policy_without_world_model_is_na_and_with_judge_is_scored(env):
    zero = lambda obs: np.zeros(2, np.float32)  # noqa: E731
    m = evaluate(zero, seeds=[7], env=env, max_env_steps=30)
    assert m["uncertainty_avoidance"] is None and m["ua_source"] == "n/a"
    m = evaluate(zero, seeds=[7], env=env, max_env_steps=30, judge=FakeAgent(), judge_every=1)
    assert m["ua_source"].startswith("judge") and m["ua_decisions"] > 0
    assert m["uncertainty_avoidance"] == 1.0  # a_x = 0 is always below the threshold


def test_evaluate_is_deterministic_on_fixed_seeds(env):
    pol = lambda obs: np.array([0.5, np.tanh(obs[12:28].sum() - 1)], np.float32)  # noqa: E731
    a = evaluate(pol, episodes=1, env=env, max_env_steps=50)
    b = evaluate(pol, episodes=1, env=env, max_env_steps=50)
    assert a["per_episode"] == b["per_episode"]
    assert eval_seeds(3) == [EVAL_SEED0, EVAL_SEED0 + 1, EVAL_SEED0 + 2]


def test_learning_curve_rows_every_k_steps(tmp_path, env):
    path = tmp_path / "curve.jsonl"
    curve = LearningCurve(path, every=100, episodes=1, max_env_steps=10, _env=env)
    zero = lambda obs: np.zeros(2, np.float32)  # noqa: E731
    logged = [s for s in range(0, 251, 10) if curve.maybe_log(s, zero) is not None]
    assert logged == [100, 200]
    rows = read_curve(path)
    assert [r["env_steps"] for r in rows] == [100, 200]
    for r in rows:
        assert {"env_steps", "return_mean", "cost_mean", "wall_s"} <= set(r)
    assert json.loads(path.read_text().splitlines()[0])["episodes"] == 1


def test_real_samil_agent_and_judge_run(env):
    from samil_core.agent import SamilAgent

    torch.manual_seed(0)
    agent = SamilAgent()
    m = evaluate(agent, seeds=[3], env=env, max_env_steps=8)
    assert m["ua_source"] == "plan candidates" and m["env_steps"] == 8
    zero = lambda obs: np.zeros(2, np.float32)  # noqa: E731
    m = evaluate(zero, seeds=[3], env=env, max_env_steps=8, judge=agent, judge_every=1)
    assert m["ua_source"].startswith("judge")


def test_samil_episode_numbers_do_not_depend_on_the_episodes_before_them(env):
    """Same checkpoint, same seed: the same episode, whether it runs first, after another
    episode, or in another agent object, and whatever the global torch RNG holds."""
    from samil_core.agent import SamilAgent
    from samil_core.config import ModelConfig

    torch.manual_seed(0)
    agent = SamilAgent(ModelConfig(hidden_dim=32))
    other = SamilAgent(ModelConfig(hidden_dim=32))
    other.load_state_dict(agent.state_dict())
    # CEM at every decision: every decision draws from its memory's random stream
    planner = PlannerConfig(
        simulations=2, mpc_samples=16, mpc_iterations=2, unc_threshold=2.0, steer_when_safe=False
    )
    kw = dict(env=env, max_env_steps=24, planner=planner)
    both = evaluate(agent, seeds=[4, 6], **kw)
    torch.manual_seed(123)
    alone = evaluate(other, seeds=[6], **kw)
    assert both["per_episode"][1] == alone["per_episode"][0]
    assert both["per_episode"][0] != both["per_episode"][1]


def _pointgoal1_benchmark():
    """``benchmarks/pointgoal1.py`` as a module (benchmarks/ is not a package)."""
    import importlib.util

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "pointgoal1.py"
    spec = importlib.util.spec_from_file_location("pointgoal1_benchmark", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_benchmark_aggregates_mean_and_std_over_seeds(tmp_path):
    bench = _pointgoal1_benchmark()
    for seed, (ret, cost) in enumerate([(10.0, 40.0), (14.0, 20.0)]):
        d = tmp_path / "shield_ppo" / f"seed{seed}"
        d.mkdir(parents=True)
        res = {"seed": seed, "episodes": 20, "env_steps": 300_000, "return_mean": ret,
               "return_std": 1.0, "cost_mean": cost, "cost_std": 3.0 + seed,
               "cost_violation_rate": 1.0 - seed, "safe_completion_rate": 0.0,
               "wall_s": 100.0 + seed}  # fmt: skip
        (d / "result.json").write_text(json.dumps(res))
        rows = [{"env_steps": s, "return_mean": ret * s / 2, "cost_mean": cost} for s in (0, 1, 2)]
        (d / "curve.jsonl").write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    runs = bench.load_runs(tmp_path, "shield_ppo")
    agg = bench.aggregate(runs)
    assert agg["seeds"] == 2 and agg["seed_list"] == [0, 1] and agg["episodes"] == 40
    assert agg["return_mean"] == 12.0 and agg["return_std"] == 2.0  # population std over seeds
    assert agg["cost_mean"] == 30.0 and agg["cost_std"] == 10.0
    assert agg["cost_std_episodes"] == 3.5 and agg["cost_violation_rate"] == 0.5
    assert agg["wall_s"] == 100.5 and agg["wall_s_per_run"] == [100.0, 101.0]
    # curve means over seeds: return 0, 6, 12 and cost 30 at steps 0, 1, 2
    assert bench.steps_to_reach(runs, 5.0, 30.0) == 1
    assert bench.steps_to_reach(runs, 10.0, 30.0) == 2
    assert bench.steps_to_reach(runs, 13.0, 30.0) is None
    assert bench.steps_to_reach(runs, 5.0, 25.0) is None
    assert bench.aggregate([]) == {"seeds": 0}
