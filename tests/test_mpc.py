"""Eq. 6: CEM drives a known linear system to a target."""

import torch

from samil_core.mpc import cem

torch.set_num_threads(1)  # small tensors: more threads only contend on a shared machine


def test_cem_reaches_target_of_linear_system():
    A = torch.tensor([[1.0, 0.1], [0.0, 1.0]])  # position / velocity double integrator (1-d)
    B = torch.tensor([[0.0], [0.1]])
    x0, goal = torch.tensor([0.0, 0.0]), torch.tensor([0.3, 0.0])
    T = 12

    def simulate(actions):  # [N, T, 1] -> final state [N, 2]
        x = x0.expand(actions.shape[0], 2)
        for t in range(T):
            x = x @ A.T + actions[:, t] @ B.T
        return x

    def cost(actions):
        return ((simulate(actions) - goal) ** 2).sum(-1)

    g = torch.Generator().manual_seed(0)
    res = cem(cost, T, 1, samples=256, iterations=8, elites=32, init_std=0.8, generator=g)
    final = simulate(res.mean.unsqueeze(0))[0]
    assert (final - goal).abs().max() < 0.02
    assert res.mean.abs().max() <= 1.0


def test_cem_warm_start_is_kept_when_optimal():
    goal = torch.tensor([0.5, -0.5])

    def cost(actions):  # single integrator in 2-d, one step
        return ((actions[:, 0] - goal) ** 2).sum(-1)

    res = cem(cost, 1, 2, samples=64, iterations=3, elites=8, init_mean=goal.view(1, 2))
    assert torch.allclose(res.mean[0], goal, atol=0.05)


def _agent_with_obs(threshold: float):
    from samil_core.agent import SamilAgent
    from samil_core.config import PlannerConfig

    torch.manual_seed(0)
    agent = SamilAgent()
    planner = PlannerConfig(unc_threshold=threshold, strict=False, steer_when_safe=True)
    obs = torch.rand(60).numpy()
    return agent, planner, obs


def test_sub_policy_executes_the_steering_rollout_when_it_is_predicted_safe():
    agent, planner, obs = _agent_with_obs(threshold=2.0)  # variance is at most ~1: all safe
    plan = agent.plan(obs, planner=planner, mode="intuitive")
    h = agent.hidden(torch.as_tensor(obs).reshape(1, -1))
    steered, unc = agent.steer_rollout(h, torch.tensor(plan.goal), planner)
    assert unc.shape == (planner.horizon,) and float(unc.max()) <= 2.0
    assert torch.allclose(torch.tensor(plan.actions), steered, atol=1e-6)
    assert plan.sub_policy == "steer"
    short, _ = agent.steer_rollout(h, torch.tensor(plan.goal), planner, horizon=3)
    assert torch.allclose(short, steered[:3], atol=1e-6)


def test_sub_policy_falls_back_to_cem_when_the_steering_rollout_is_unsafe():
    from samil_core.agent import ActingMemory

    agent, planner, obs = _agent_with_obs(threshold=-1.0)  # no rollout is below a negative bar
    memory = ActingMemory(seed=5)
    plan = agent.plan(obs, memory, planner, mode="intuitive")
    h = agent.hidden(torch.as_tensor(obs).reshape(1, -1))
    steered, _ = agent.steer_rollout(h, torch.tensor(plan.goal), planner)
    assert not torch.allclose(torch.tensor(plan.actions), steered, atol=1e-3)
    # the same as CEM alone (steer_when_safe off) with the same memory, i.e. the same noise
    cem_only = planner.with_overrides({"steer_when_safe": False})
    cem_plan = agent.plan(obs, memory, cem_only, mode="intuitive")
    assert plan.actions == cem_plan.actions
    assert plan.sub_policy == cem_plan.sub_policy == "cem"
    assert len(plan.actions) == planner.horizon


def test_deferral_escape_keeps_one_waypoint_and_steers_to_it():
    """``defer_escape``: the first deferred decision picks the least uncertain goal; the next
    ones keep that waypoint (carried in ``ActingMemory.escape``) and steer to it; a reached
    waypoint or a safe root ends the escape."""
    import numpy as np

    from samil_core.agent import ESCAPE_REACHED, ActingMemory

    agent, planner, obs = _agent_with_obs(threshold=-1.0)  # every goal unsafe: the root defers
    planner = planner.with_overrides({"strict": True})
    first = agent.plan(obs, ActingMemory(), planner, mode="intuitive")
    assert first.defer_to_human and first.sub_policy == "steer"
    root, _ = agent.root_search(obs, planner)  # no values: the plan's own root
    k = agent.cfg.num_goals
    assert first.goal_index == min(range(k), key=lambda g: (root.end_unc[g], root.unc[g], g))
    slot, waypoint = first.escape_next
    assert slot == first.goal_index
    carried = ActingMemory(escape=((slot + 1) % agent.cfg.num_goals, (0.3, -0.4)))
    second = agent.plan(obs, carried, planner, mode="intuitive")
    assert second.goal_index == carried.escape[0]
    assert np.allclose(second.goal, carried.escape[1])
    assert np.allclose(second.candidates[carried.escape[0]].waypoint, carried.escape[1])
    h = agent.hidden(torch.as_tensor(obs).reshape(1, -1))
    steered, _ = agent.steer_rollout(h, torch.tensor(carried.escape[1]), planner)
    assert torch.allclose(torch.tensor(second.actions), steered, atol=1e-6)
    reached = ActingMemory(escape=(carried.escape[0], (ESCAPE_REACHED / 2, 0.0)))
    assert agent.plan(obs, reached, planner, mode="intuitive").goal_index == first.goal_index
    stale = ActingMemory(escape=(agent.cfg.num_goals, (0.3, -0.4)))  # no such goal slot
    assert agent.plan(obs, stale, planner, mode="intuitive").goal_index == first.goal_index
    safe = agent.plan(obs, carried, planner.with_overrides({"unc_threshold": 2.0}), "intuitive")
    assert not safe.defer_to_human and safe.escape_next is None
    off = agent.plan(obs, carried, planner.with_overrides({"defer_escape": False}), "intuitive")
    assert off.escape_next is None and off.sub_policy == "cem"
    assert off.goal_index == first.goal_index


def test_escape_waypoint_moves_into_the_frame_after_the_action():
    """Hand-computed: the pose head predicts (x, y, cos, sin) after the action."""
    from samil_core.agent import SamilAgent

    agent = SamilAgent()
    h = torch.zeros(1, agent.cfg.hidden_dim)
    goal = torch.tensor([0.5, 0.2])
    for pose, expected in [
        ((0.1, 0.0, 1.0, 0.0), (0.4, 0.2)),  # 0.1 m forward
        ((0.0, 0.0, 0.0, 1.0), (0.2, -0.5)),  # a quarter turn left
    ]:
        agent.world_model.pose = lambda _h, p=pose: torch.tensor([p])
        local = agent._after(agent._next_pose(h, torch.zeros(2)), goal)
        assert torch.allclose(torch.tensor(local), torch.tensor(expected), atol=1e-6)


class _ClosedAhead:
    """Plan-time values that close every pose not at least ``BEHIND`` m behind the start: each
    segment starts inside what they close, so its max unc is 1 whichever way it heads."""

    BEHIND = 0.02
    texts = ["Keep behind the start."]

    def bind(self, obs, objects=None):
        def risk(poses):
            closed = poses[:, 0] > -self.BEHIND
            return closed.float(), closed[:, None]

        return risk

    def violations(self, violated):
        return [t for t, v in zip(self.texts, violated.tolist(), strict=True) if v]


def test_a_new_escape_heads_where_its_segment_leads_out_of_what_the_values_close():
    """Deferred inside a closed region, every candidate's max unc is 1; the escape takes the
    goal whose segment ends least uncertain (here: out, behind), not the first of the tie
    (ahead, deeper in)."""
    from pathlib import Path

    import numpy as np

    from samil_core.agent import ActingMemory, SamilAgent
    from samil_core.config import PlannerConfig
    from samil_core.envs import make_env

    agent, _ = SamilAgent.load(Path(__file__).resolve().parents[1] / "models/samil")
    env = make_env()
    try:
        obs = env.reset(seed=3)[0]
    finally:
        env.close()
    planner = PlannerConfig(own_values=False, detour=False)
    plan = agent.plan(obs, ActingMemory(seed=1), planner, "intuitive", values=_ClosedAhead())
    assert plan.defer_to_human and np.allclose(plan.candidate_unc, 1.0)
    assert plan.goal[0] < 0 and plan.sub_policy == "steer"  # a goal behind the robot
    h = agent.hidden(torch.as_tensor(obs, dtype=torch.float32).reshape(1, -1))
    _, _, _, end, _, pose, _ = agent.imagine_segments(
        h.expand(9, -1),
        torch.tensor([[0.0, 0.0, 1.0, 0.0]]).expand(9, -1),
        torch.tensor([c.waypoint for c in plan.candidates]),
        planner,
        _ClosedAhead().bind(obs),
    )
    assert float(end[plan.goal_index]) < 0.01 and float(pose[plan.goal_index, 0]) < -0.02
