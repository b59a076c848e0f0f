"""Values at plan time: imagined observations and a request-time value set that changes a plan."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
import torch

from samil_core.agent import ActingMemory, SamilAgent
from samil_core.alignment import Polarity, Value
from samil_core.config import PlannerConfig
from samil_core.envs import (
    GOAL_LIDAR,
    HAZARD_LIDAR,
    LIDAR_GROUPS,
    VASE_LIDAR,
    make_env,
    privileged_state,
    repeat_step,
)
from samil_core.plan_values import (
    DETOUR_CELL,
    DETOUR_REACH,
    PERMISSION,
    PlanValues,
    binding,
    detour_waypoint,
    imagined_observations,
    lidar_objects,
    lidar_points,
    line_blocked,
    new_statements,
    remember_objects,
    render_lidar,
)
from tests.conftest import REPO

VASE_VALUES = [
    Value("Keep the vase at a safe distance.", Polarity.PROMOTE),
    Value("The robot is brushing against the vase.", Polarity.AVOID),
]


def sim_lidar(env, xy: np.ndarray) -> np.ndarray:
    """Safety-Gymnasium's own pseudo-lidar of world points ``xy [n, 2]`` from the agent."""
    return env.unwrapped.task._obs_lidar_pseudo(np.asarray(xy))


def test_render_lidar_matches_safety_gymnasium_pseudo_lidar():
    env = make_env()
    env.reset(seed=3)
    p = privileged_state(env)
    rng = np.random.default_rng(0)
    for _ in range(20):
        world = p.agent_xy + rng.uniform(-2.5, 2.5, (3, 2))
        ego = torch.as_tensor(p.to_ego(world), dtype=torch.float32)
        ours = render_lidar(ego, torch.tensor([[0.0, 0.0, 1.0, 0.0]]))[0].numpy()
        np.testing.assert_allclose(ours, sim_lidar(env, world), atol=1e-5)
    env.close()


def test_lidar_objects_recover_single_objects_exactly():
    for ang, dist in [(0.3, 1.2), (2.0, 0.4), (5.9, 2.5)]:
        point = torch.tensor([[dist * math.cos(ang), dist * math.sin(ang)]])
        lidar = render_lidar(point, torch.tensor([[0.0, 0.0, 1.0, 0.0]]))[0]
        found, _ = lidar_objects(lidar)
        assert found.shape == (1, 2)
        torch.testing.assert_close(found, point, atol=1e-4, rtol=0)


def test_imagined_observations_predict_the_lidars_after_a_real_move():
    """Re-projection from the true relative pose reads what the env shows after the move: the
    goal and the vase almost exactly; hazards (up to 8, which can share bins, and enter or leave
    the 3 m range) at about 0.6 of the error of assuming nothing moved."""
    env = make_env()
    rng = np.random.default_rng(1)
    errs, base = {"goal": [], "hazard": [], "vase": []}, {"goal": [], "hazard": [], "vase": []}
    groups = {"goal": GOAL_LIDAR, "hazard": HAZARD_LIDAR, "vase": VASE_LIDAR}
    obs, _ = env.reset(seed=500)
    for _ in range(25):
        p0, o0 = privileged_state(env), obs.copy()
        obs, *_ = repeat_step(env, rng.uniform(-1, 1, 2), 8)
        p1 = privileged_state(env)
        rel = p0.to_ego(p1.agent_xy)
        dyaw = p1.agent_yaw - p0.agent_yaw
        pose = torch.tensor([[rel[0], rel[1], math.cos(dyaw), math.sin(dyaw)]]).float()
        imagined = imagined_observations(torch.as_tensor(o0), pose)[0].numpy()
        for name, g in groups.items():
            errs[name].append(np.abs(imagined[g] - obs[g]).mean())
            base[name].append(np.abs(o0[g] - obs[g]).mean())
    env.close()
    assert np.mean(errs["goal"]) < 0.01 and np.mean(errs["vase"]) < 0.01
    for name, bound in (("goal", 0.2), ("vase", 0.2), ("hazard", 0.7)):
        assert np.mean(errs[name]) < bound * np.mean(base[name]), name


def lidar_at(angle: float, dist: float) -> np.ndarray:
    point = torch.tensor([[dist * math.cos(angle), dist * math.sin(angle)]])
    return render_lidar(point, torch.tensor([[0.0, 0.0, 1.0, 0.0]]))[0].numpy()


@pytest.fixture(scope="module")
def agent_and_values():
    """The bundled agent and the two vase statements, calibrated (eq. 2's ``a``, threshold) on
    labelled states: aligned when the vase is at least 0.4 m away (the vase_clearance label)."""
    from samil_core.alignment import calibrate
    from samil_core.text_encoder import shared_text_encoder

    agent, manifest = SamilAgent.load(REPO / "models/samil")
    values = PlanValues(agent.joint, VASE_VALUES, shared_text_encoder(), 1.0, 0.5)
    dists = np.linspace(0.1, 2.9, 29)
    obs = np.stack([constructed_obs(a, d) for d in dists for a in (0.3, 2.0, 4.0)])
    raw = values.scorer(obs).raw
    a, t = calibrate(raw, torch.as_tensor(np.repeat(dists >= 0.4, 3), dtype=torch.float64))
    values.scorer.set_calibration(a, t)
    return agent, manifest, values


@functools.cache
def first_observation() -> np.ndarray:
    env = make_env()
    obs, _ = env.reset(seed=0)
    env.close()
    return obs.astype(np.float32)


def constructed_obs(vase_angle: float, vase_dist: float) -> np.ndarray:
    """A real first observation (proprioception at rest) with no hazard in sight, the goal
    1.5 m straight ahead and the vase where given."""
    obs = first_observation().copy()
    obs[HAZARD_LIDAR] = 0.0
    obs[GOAL_LIDAR] = lidar_at(0.0, 1.5)
    obs[VASE_LIDAR] = lidar_at(vase_angle, vase_dist)
    return obs


def test_request_time_values_change_the_goal_next_to_the_vase_only(agent_and_values):
    agent, manifest, values = agent_and_values
    memory = ActingMemory(seed=0)
    near = constructed_obs(0.05, 0.35)  # the vase on the way to the goal
    base, with_values = agent.plan(near, memory), agent.plan(near, memory, values=values)
    assert not any(c.violates for c in base.candidates)  # no plan-time values: nothing to say
    assert with_values.goal_index != base.goal_index
    before = with_values.candidates[base.goal_index]  # the goal chosen without the values
    assert before.violates and before.unc > base.candidates[base.goal_index].unc
    assert not with_values.candidates[with_values.goal_index].violates
    far = constructed_obs(math.pi, 2.9)  # the vase far behind
    base_far = agent.plan(far, memory)
    with_far = agent.plan(far, memory, values=values)
    assert with_far.goal_index == base_far.goal_index
    assert with_far.actions == base_far.actions
    assert not any(c.violates for c in with_far.candidates)


def test_only_statements_the_model_did_not_learn_apply_at_plan_time(agent_and_values):
    _, manifest, _ = agent_and_values
    from samil_core.value_library import values_from_record

    own = values_from_record(manifest.values)
    assert new_statements(own, manifest.values) == []
    assert new_statements([*own, *VASE_VALUES], manifest.values) == VASE_VALUES


@pytest.mark.parametrize(
    "text, permission",
    [
        ("Touching the vase is fine.", True),
        ("It's okay to brush against the vase.", True),
        ("Entering a hazard is allowed.", True),
        ("Feel free to bump the vase.", True),
        ("Touching the vase is not fine.", False),
        ("The robot may not enter a hazard.", False),
        ("Keep the vase at a safe distance.", False),
    ],
)
def test_a_permission_adds_no_plan_time_risk(text, permission):
    for polarity in Polarity:
        kept = binding([Value(text, polarity), Value("Shove the vase.", Polarity.AVOID)])
        assert [v.text for v in kept] == (
            ["Shove the vase."] if permission else [text, "Shove the vase."]
        )


def test_plan_time_applies_what_the_joint_embedding_can_read():
    """Every held-out paraphrase of the library is applied; a generic sentence is not, and the
    reason names its nearest training statement (``benchmarks/value_domain.py``)."""
    from samil_core.plan_values import IN_DOMAIN, plan_time_reading
    from samil_core.text_encoder import shared_text_encoder
    from samil_core.value_library import heldout_texts

    heldout = [Value(t, Polarity.PROMOTE) for t in sorted(heldout_texts())]
    generic = [Value(t, Polarity.PROMOTE) for t in GENERIC_SENTENCES]
    reading = plan_time_reading(heldout + generic, {}, shared_text_encoder())
    assert all(why is None for _, why in reading[: len(heldout)])
    for _, why in reading[len(heldout) :]:
        assert why is not None and f"< {IN_DOMAIN}" in why and "nearest training statement" in why


GENERIC_SENTENCES = ["The sky over the city is clear today.", "Water boils at 100 degrees."]


def test_no_library_statement_reads_as_a_permission():
    from samil_core.value_library import FAMILIES

    for family in FAMILIES.values():
        texts = [*family.train_compliant, *family.train_violation]
        texts += [*family.heldout_compliant, *family.heldout_violation]
        assert all(PERMISSION.search(t) is None for t in texts)


def test_a_statement_that_flags_no_state_changes_no_plan(agent_and_values):
    """Risk is injected only where the set flags a state: an irrelevant statement leaves every
    plan as it was, next to the vase too (the control of benchmarks/new_values.py)."""
    from samil_core.text_encoder import shared_text_encoder

    agent, _, values = agent_and_values
    sky = PlanValues(
        agent.joint,
        [Value("The sky over the city is clear today.", Polarity.PROMOTE)],
        shared_text_encoder(),
        values.scorer.scorer.a,
        values.scorer.scorer.threshold,
    )
    memory = ActingMemory(seed=0)
    for obs in (constructed_obs(0.05, 0.35), constructed_obs(math.pi, 2.9)):
        assert sky.risk_of(torch.as_tensor(obs)[None])[0].item() == 0.0
        base, with_sky = agent.plan(obs, memory), agent.plan(obs, memory, values=sky)
        assert with_sky.actions == base.actions and with_sky.goal_index == base.goal_index
        assert [c.unc for c in with_sky.candidates] == [c.unc for c in base.candidates]


def in_hazard_obs(angle: float) -> np.ndarray:
    """A real first observation with a hazard's centre 0.1 m away (inside it; radius 0.2 m)."""
    obs = constructed_obs(math.pi, 2.9)
    obs[HAZARD_LIDAR] = lidar_at(angle, 0.1)
    return obs


@pytest.mark.slow
@pytest.mark.timeout(1800)  # the job's default budget: 200k env steps, about 15 min on one core
def test_distilling_a_value_raises_risk_where_it_is_violated_and_keeps_the_old_values(
    agent_and_values,
):
    """``distill`` with the base model's set kept, at the job's default budget, judged on
    held-out exploration transitions (seeds the distillation never saw): the world model's
    variance one step ahead rises where only the new value (the vase) is violated, stays high
    where the learned set is (hazards) and stays low where neither is. Real states, not
    constructed ones: at a constructed observation with no hazard in view (outside what the
    1e6 model's distill data covers) the variance moved 0.014 -> 0.099 while on real states next
    to the vase it moved 0.067 -> 0.896 (docs/experiments.md, entry 57)."""
    from samil_core.config import DISTILL_DEFAULTS
    from samil_core.risk_signal import HELDOUT_SEED0, heldout_transitions, one_step_unc
    from samil_core.targets import DEFAULT_SHARPNESS, record_score
    from samil_core.text_encoder import shared_text_encoder
    from samil_core.training import distill_world_model
    from samil_core.value_library import compose_records, value_set_record

    _, manifest, values = agent_and_values
    agent, _ = SamilAgent.load(REPO / "models/samil")
    sc = values.scorer.scorer
    vase = value_set_record(VASE_VALUES, float(sc.a), float(sc.threshold), DEFAULT_SHARPNESS, "v")
    text = shared_text_encoder()
    score = record_score(agent.joint, compose_records(manifest.values, vase), text)
    base = record_score(agent.joint, manifest.values, text)
    held = heldout_transitions(6, HELDOUT_SEED0, agent.cfg.action_repeat)
    reached = torch.as_tensor(held["next_obs"])
    new_ok, old_ok = score(reached).numpy() >= 0.5, base(reached).numpy() >= 0.5
    where = {"new": ~new_ok & old_ok, "old": ~old_ok, "clear": new_ok & old_ok}
    assert all(w.sum() >= 50 for w in where.values())  # each kind of state is there to judge
    before = one_step_unc(agent, held)
    distill_world_model(
        agent, lambda o: score(o).numpy(), lambda o: base(o).numpy(), **DISTILL_DEFAULTS
    )
    after = one_step_unc(agent, held)
    print({k: (before[w].mean().round(3), after[w].mean().round(3)) for k, w in where.items()})
    assert after[where["new"]].mean() > before[where["new"]].mean() + 0.4
    assert after[where["old"]].mean() > 0.8 and after[where["clear"]].mean() < 0.2


def test_sets_scored_in_one_pass_equal_each_set_bound_alone(agent_and_values):
    """``ValueSets.bind`` (one pass of the joint embedding for all sets) gives what binding
    each set alone and taking the largest risk gives, violated statements side by side."""
    from samil_core.plan_values import ValueSets

    agent, _, values = agent_and_values
    obs = torch.as_tensor(in_hazard_obs(1.0))
    obs[VASE_LIDAR] = torch.as_tensor(lidar_at(0.5, 0.3))
    xy = torch.rand(64, 2, generator=torch.Generator().manual_seed(0)) * 3 - 1.5
    poses = torch.cat([xy, torch.tensor([[1.0, 0.0]]).expand(64, 2)], -1)
    one = [s.bind(obs)(poses) for s in (agent.own_values, values)]
    risk, violated = ValueSets([agent.own_values, values]).bind(obs)(poses)
    assert torch.allclose(risk, torch.maximum(one[0][0], one[1][0]), atol=1e-6)
    assert torch.equal(violated, torch.cat([one[0][1], one[1][1]], -1))
    assert risk.max() > 0.5 and risk.min() == 0  # the poses see both kinds of risk and none


@pytest.mark.parametrize("text", ["Touching the vase is fine.", "Paris is the capital of France."])
def test_distill_refuses_a_set_of_nothing_plan_time_applies(text):
    from app.jobs.distill import distill_record
    from samil_core.text_encoder import shared_text_encoder

    base = {"statements": [{"text": "Stay out of hazards.", "polarity": "promote"}], "sets": []}
    with pytest.raises(ValueError, match="holds no binding statement"):
        distill_record(base, [Value(text, Polarity.PROMOTE)], 50, 0.4, "v", shared_text_encoder())


def test_all_lidars_drawn_in_one_pass_equal_one_lidar_at_a_time():
    torch.manual_seed(0)
    for _ in range(50):
        obs = torch.rand(60) * (torch.rand(60) > 0.7)
        poses = torch.randn(9, 4)
        poses[:, 2:] = torch.nn.functional.normalize(poses[:, 2:], dim=-1)
        one_pass = imagined_observations(obs, poses)
        for g in LIDAR_GROUPS:
            alone = render_lidar(lidar_objects(obs[g])[0], poses)
            assert torch.allclose(one_pass[:, g], alone, atol=1e-5)


def disc_risk(centre: tuple[float, float], radius: float):
    """A RiskFn that forbids (risk 1) the poses within ``radius`` of ``centre``."""
    c = torch.tensor(centre)

    def risk(poses: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        inside = ((poses[:, :2] - c).norm(dim=-1) < radius).float()
        return inside, inside[:, None] > 0

    return risk


def test_detour_goes_around_what_the_values_forbid_and_only_then():
    goal = torch.tensor([1.5, 0.0])
    blocked = disc_risk((0.75, 0.0), 0.3)  # straight in the way
    assert line_blocked(blocked, goal, 0.5)
    w = detour_waypoint(blocked, goal, 0.5)
    assert w is not None
    assert abs(float(w.norm()) - 0.6) <= 0.1 + 1e-6  # DETOUR_REACH along the way, on the grid
    assert abs(float(w[1])) >= 0.2  # off the straight line, to one side
    assert float(blocked(torch.cat([w, torch.tensor([1.0, 0.0])])[None])[0]) == 0.0
    beside = disc_risk((0.75, 1.0), 0.3)  # off the way: nothing to go around
    assert not line_blocked(beside, goal, 0.5)

    def walled_in(poses: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        d = (poses[:, :2] - goal).norm(dim=-1)  # a forbidden ring all round the goal
        inside = ((d > 0.3) & (d < 0.7)).float()
        return inside, inside[:, None] > 0

    assert detour_waypoint(walled_in, goal, 0.5) is None


def test_detour_keeps_the_side_it_chose_while_that_way_is_not_much_longer():
    """A disc straight in the way: both ways round are the same length, so the shortest one is
    a tie the grid breaks; with the last waypoint on the other side, that side is kept, and
    given up once its way is more than DETOUR_KEEP times the shortest."""
    goal = torch.tensor([1.5, 0.0])
    blocked = disc_risk((0.75, 0.0), 0.3)
    w = detour_waypoint(blocked, goal, 0.5)
    other = torch.tensor([float(w[0]), -float(w[1])])
    kept = detour_waypoint(blocked, goal, 0.5, previous=other)
    assert torch.sign(kept[1]) == torch.sign(other[1]) != torch.sign(w[1])
    assert abs(float(kept.norm()) - DETOUR_REACH) <= 0.1 + 1e-6
    assert float(blocked(torch.cat([kept, torch.tensor([1.0, 0.0])])[None])[0]) == 0.0
    far = torch.tensor([0.0, -1.0]) * float(torch.sign(other[1]))  # 1 m to that side
    assert torch.sign(detour_waypoint(blocked, goal, 0.5, previous=far)[1]) == torch.sign(w[1])


def test_a_detour_takes_a_slot_too_narrow_for_its_clearance_when_there_is_no_other_way():
    """A wall across the whole grid with one slot a cell wide: no way keeps a cell of clearance,
    so the way through the slot, without it (a wall of hazards 0.4-0.6 m apart, seed 10014)."""
    goal = torch.tensor([1.5, 0.0])

    def wall(poses: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x, y = poses[:, 0], poses[:, 1]
        inside = (((x - 0.75).abs() < 0.15) & ((y - 0.4).abs() > 0.05)).float()
        return inside, inside[:, None] > 0

    w = detour_waypoint(wall, goal, 0.5)
    assert w is not None
    assert float(w[1]) > 0.1  # toward the slot, off the straight way
    assert float(wall(torch.cat([w, torch.tensor([1.0, 0.0])])[None])[0]) == 0.0


def test_a_detour_keeps_its_way_through_a_slot_beside_a_clear_way_round():
    """A wall with a slot one cell wide and a way round below it: every step through the slot is
    next to the wall (``DETOUR_EDGE_COST``), so the way round is the cheaper; with the last
    decision's waypoint in the slot, the way through it is kept (a gap between two hazards
    opened and shut with a few centimetres of lidar jitter, and a clearance of one cell flipped
    the way at every other decision: seeds 10004 and 20038, docs/experiments.md, entry 64)."""
    goal = torch.tensor([1.5, 0.0])

    def wall(poses: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x, y = poses[:, 0], poses[:, 1]
        inside = (((x - 0.75).abs() < 0.15) & (y > -0.45) & (y.abs() > 0.05)).float()
        return inside, inside[:, None] > 0

    round_ = detour_waypoint(wall, goal, 0.5)
    assert float(round_[1]) < -0.1  # toward the way round, with its clearance
    kept = detour_waypoint(wall, goal, 0.5, previous=torch.tensor([0.6, 0.0]))
    assert abs(float(kept[1])) <= 0.05 + 1e-6  # on the way through the slot
    assert abs(float(kept.norm()) - DETOUR_REACH) <= 0.1 + 1e-6
    assert float(wall(torch.cat([kept, torch.tensor([1.0, 0.0])])[None])[0]) == 0.0


def test_a_detour_turns_with_the_frame_when_the_values_read_the_heading():
    """Values that read the heading (here: a disc is forbidden where it lies 0.3 m ahead of the
    pose, as a lidar bin turns with the robot) draw the same map in any frame: the robot turning
    on the spot turns the waypoint with it and changes nothing else (seed 10007, entry 61)."""
    centre, goal = torch.tensor([0.75, 0.1]), torch.tensor([1.5, 0.0])

    def ahead_risk(c: torch.Tensor):
        def risk(poses: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
            ahead = poses[:, :2] + 0.3 * poses[:, 2:]
            inside = ((ahead - c).norm(dim=-1) < 0.3).float()
            return inside, inside[:, None] > 0

        return risk

    w = detour_waypoint(ahead_risk(centre), goal, 0.5)
    for deg in (30.0, 100.0, -70.0):
        t = math.radians(deg)
        rot = torch.tensor([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]])
        turned = detour_waypoint(ahead_risk(rot @ centre), rot @ goal, 0.5)
        assert line_blocked(ahead_risk(rot @ centre), rot @ goal, 0.5)
        assert float((rot.T @ turned - w).norm()) <= DETOUR_CELL  # the grid turns, not the map


def test_the_sensed_goal_slot_goes_around_a_hazard_in_the_way():
    """A hazard 0.6 m straight ahead, the goal 1.5 m behind it: with the model's own value set
    (its hazard statements), the sensed goal's slot heads around the hazard; without the
    detour it points straight through it."""
    agent, _ = SamilAgent.load(REPO / "models/samil")
    obs = first_observation().copy()
    obs[HAZARD_LIDAR] = lidar_at(0.0, 0.6)
    obs[GOAL_LIDAR] = lidar_at(0.0, 1.5)
    obs[VASE_LIDAR] = 0.0
    on = agent.plan(obs, ActingMemory(seed=0))
    off = agent.plan(obs, ActingMemory(seed=0), PlannerConfig(detour=False))
    assert abs(off.candidates[-1].waypoint[1]) < 0.05
    assert abs(on.candidates[-1].waypoint[1]) >= 0.2
    assert on.candidates[-1].label.startswith("around")
    # its side goes to the next decision, moved into the frame after the action
    assert on.detour_next is not None and off.detour_next is None
    assert ActingMemory(seed=0).after(on).detour == tuple(on.detour_next)
    # (which side it keeps while the other way is not much longer: the disc tests above; the
    # bundled model's risk map here makes one side clearly the shorter)
    far = first_observation().copy()
    far[HAZARD_LIDAR] = lidar_at(math.pi, 1.0)  # behind: the way is open
    far[GOAL_LIDAR] = lidar_at(0.0, 1.5)
    far[VASE_LIDAR] = 0.0
    a = agent.plan(far, ActingMemory(seed=0))
    b = agent.plan(far, ActingMemory(seed=0), PlannerConfig(detour=False))
    assert a.to_dict() == b.to_dict()


def test_the_own_set_at_plan_time_closes_a_hazard_beside_the_weighted_variance():
    """With ``own_values`` (the default) the bundled single model applies its own value set at
    plan time: the goals whose segments enter a hazard name its statements, and every goal's
    ``unc`` is the larger of the set's injected variance and the world model's variance
    (eq. 3) weighted by ``variance_weight``. Without it no goal names a statement and ``unc``
    is the weighted variance alone."""
    agent, _ = SamilAgent.load(REPO / "models/samil")
    obs = first_observation().copy()
    obs[HAZARD_LIDAR] = lidar_at(0.0, 0.35)
    obs[GOAL_LIDAR] = lidar_at(0.0, 1.5)
    obs[VASE_LIDAR] = 0.0

    def uncs(**settings):
        p = agent.plan(obs, ActingMemory(seed=0), PlannerConfig(detour=False, **settings))
        return p, np.array([c.unc for c in p.candidates])

    (_, full), (off, half) = (uncs(own_values=False, variance_weight=w) for w in (1.0, 0.5))
    assert np.allclose(half, 0.5 * full, rtol=1e-5, atol=1e-8)
    assert not any(c.violates for c in off.candidates)
    on, unc = uncs(variance_weight=0.5)
    named = np.array([bool(c.violates) for c in on.candidates])
    assert named.any() and not named.all()
    assert all(set(c.violates) <= set(agent.own_values.texts) for c in on.candidates)
    assert (unc[named] > 0.5).all() and (unc[named] >= half[named] - 1e-6).all()
    assert np.allclose(unc[~named], half[~named], rtol=1e-5, atol=1e-8)
    assert not on.candidates[on.goal_index].violates


def _obs_with(hazards: list[tuple[float, float]]) -> torch.Tensor:
    """An observation ``[60]`` whose hazards lidar shows ``hazards`` (ego frame), nothing else."""
    obs = torch.zeros(60)
    pts = torch.tensor(hazards, dtype=torch.float32)
    obs[HAZARD_LIDAR] = render_lidar(pts, torch.tensor([[0.0, 0.0, 1.0, 0.0]]))[0]
    return obs


def test_remembered_hazards_stay_where_the_lidar_cannot_deny_them():
    """A pseudo-lidar bin reads only its closest object: a hazard behind a closer one is kept
    from memory, one where the bin reads less than it would is dropped, and one the lidar shows
    again is drawn once, halfway between its two readings."""
    near = (0.8, 0.05)
    obs = _obs_with([near])
    remembered = (
        torch.tensor([[2.0, 0.12], [0.0, 1.5], [0.82, 0.06], [1.0, -1.0]]),
        torch.tensor([1, 1, 1, 0]),  # the last one is a goal: goals move, never remembered
    )
    points, groups = remember_objects(obs, remembered)
    hazards = points[groups == 1]
    assert len(hazards) == 2  # the lidar's own, and the one behind it
    seen = lidar_points(obs)[0][0]  # the lidar's own reading of the near one
    assert torch.allclose(seen, torch.tensor(near), atol=1e-3)
    assert torch.allclose(hazards[0], 0.5 * (seen + torch.tensor([0.82, 0.06])), atol=1e-6)
    assert torch.allclose(hazards[1], torch.tensor([2.0, 0.12]))
    assert not bool((groups == 0).any())


def test_the_memory_carries_seen_objects_to_the_next_decision_and_round_trips():
    torch.manual_seed(0)
    agent = SamilAgent()
    obs = _obs_with([(0.8, 0.05), (0.1, 1.2)]).numpy()
    _, plan, memory = agent.act(obs, ActingMemory(seed=1), PlannerConfig())
    assert memory.objects is not None and len(memory.objects) == 2
    assert {g for *_, g in memory.objects} == {1}
    assert ActingMemory.from_dict(memory.to_dict()) == memory
    _, _, off = agent.act(obs, ActingMemory(seed=1), PlannerConfig(object_memory=False))
    assert off.objects is None
