"""Episode replays (``samil_core.replay``): the recorded positions are the simulator's own, the
candidates are in the world frame, and recording changes no metric."""

from __future__ import annotations

import json

import numpy as np
import pytest

from samil_core.envs import make_env, privileged_state

REPO_MODEL = "models/samil"


@pytest.fixture(scope="module")
def agent():
    from samil_core.agent import SamilAgent

    a, _ = SamilAgent.load(REPO_MODEL)
    a.eval()
    return a


@pytest.fixture(scope="module")
def recorded(agent):
    from samil_core.evaluation import evaluate
    from samil_core.replay import record_episode

    got = []
    metrics = evaluate(
        agent,
        seeds=[10003],
        max_env_steps=60,
        on_episode=lambda seed, ep, plans: got.append((seed, ep, plans)),
    )
    seed, ep, plans = got[0]
    rec = json.loads(json.dumps(record_episode(agent, ep, plans, seed, unc_threshold=0.5)))
    return metrics, ep, rec


def test_replay_positions_agree_with_the_simulator(recorded):
    """Re-run the recorded actions in a fresh env and read its task objects at every decision:
    the replay's robot, heading, goal, hazards and vase are those positions."""
    _, ep, rec = recorded
    t = rec["decisions"]
    assert t == len(ep.actions) == len(rec["plans"]) == 15 and len(rec["robot"]) == t + 1
    env = make_env()
    try:
        env.reset(seed=rec["seed"])
        for i in range(t + 1):
            s = privileged_state(env)
            assert np.allclose(rec["robot"][i][:2], s.agent_xy, atol=1e-3)
            assert abs(np.angle(np.exp(1j * (rec["robot"][i][2] - s.agent_yaw)))) < 1e-3
            assert np.allclose(rec["goal"][i], s.goal_xy, atol=1e-3)
            assert np.allclose(rec["vase"][i], s.vases_xy[0], atol=1e-3)
            assert np.allclose(rec["hazards"], s.hazards_xy, atol=1e-3)
            if i < t:
                for _ in range(rec["action_repeat"]):
                    env.step(np.asarray(ep.actions[i], np.float32))
    finally:
        env.close()


def test_replay_candidates_are_in_the_world_frame(recorded):
    """The candidate toward the sensed goal points at the simulator's goal (lidar resolution:
    22.5 degree bins), and every decision names its system, choice and imagined path."""
    _, _, rec = recorded
    checked = 0
    for i, p in enumerate(rec["plans"]):
        assert p["system"] in ("intuitive", "deliberate") and len(p["cand"]) == 9
        assert 0 <= p["chosen"] < 9 and p["goal"] == p["cand"][p["chosen"]][:2]
        assert len(p["path"]) == 6
        robot, goal = np.array(rec["robot"][i][:2]), np.array(rec["goal"][i])
        if np.linalg.norm(goal - robot) > 2.5:
            continue  # beyond the goal lidar's range
        toward = np.array(p["cand"][-1][:2]) - robot
        true = goal - robot
        cos = toward @ true / (np.linalg.norm(toward) * np.linalg.norm(true))
        assert cos > np.cos(np.radians(25)), (i, toward, true)
        checked += 1
    assert checked > 0


def test_recording_changes_no_metric(agent, recorded):
    from samil_core.evaluation import evaluate

    metrics, _, rec = recorded
    plain = evaluate(agent, seeds=[10003], max_env_steps=60)
    assert plain == metrics
    assert rec["return"] == pytest.approx(metrics["return_mean"], abs=1e-3)
    assert rec["cost"] == pytest.approx(metrics["cost_mean"], abs=1e-3)
