"""The (untrained) agent acts on the real SafetyPointGoal1-v0, and the adapter's labels hold."""

import numpy as np
import pytest
import torch

from samil_core.agent import ActingMemory, SamilAgent, steer
from samil_core.config import PlannerConfig
from samil_core.envs import (
    GOAL_LIDAR,
    LIDAR_BINS,
    OBS_DIM,
    lidar_to_ego_points,
    make_env,
    privileged_state,
    run_episode,
)
from samil_core.goals import sensed_goal
from samil_core.skybox import library_compile

torch.set_num_threads(1)  # small tensors: more threads only contend on a shared machine


def test_untrained_agent_runs_200_steps_of_the_real_env():
    torch.manual_seed(0)
    agent = SamilAgent()
    planner = PlannerConfig(simulations=4, mpc_samples=32)
    plans, memory = [], ActingMemory(seed=0)

    def policy(obs):
        nonlocal memory
        assert obs.shape == (OBS_DIM,)
        action, plan, memory = agent.act(obs, memory, planner)
        plans.append(plan)
        return action

    ep = run_episode(
        make_env(), policy, seed=0, action_repeat=agent.cfg.action_repeat, max_env_steps=200
    )
    assert ep.env_steps == 200
    decisions = 200 // agent.cfg.action_repeat
    assert ep.actions.shape == (decisions, 2) and len(plans) == decisions
    assert memory.decisions == decisions and memory.seed == 0
    assert np.all(np.abs(ep.actions) <= 1.0)
    assert np.allclose(ep.actions, [p.action for p in plans])  # the plans' actions were executed
    p = plans[-1]
    assert len(p.candidates) == agent.cfg.num_goals
    assert p.system in ("intuitive", "deliberate")
    assert all(c.unc >= 0 for c in p.candidates)


def test_goal_lidar_locates_the_goal_that_the_simulator_holds():
    """The goal lidar, read as the agent reads it, agrees with the privileged goal position:
    the strongest bin gives the distance (a bin reads (3 - d) / 3) and the bearing's sector;
    the bin's centre point is within half a sector of the goal, and ``sensed_goal`` (the
    reading-weighted bearing of the peak and its neighbours) within 5 mm."""
    env = make_env()
    sector = 2 * np.pi / LIDAR_BINS
    for seed in (1, 2):
        obs, _ = env.reset(seed=seed)
        priv = privileged_state(env)
        goal = priv.to_ego(priv.goal_xy)
        dist = np.linalg.norm(goal)
        lidar = obs[GOAL_LIDAR]
        peak = int(np.argmax(lidar))
        assert abs(dist - 3 * (1 - lidar[peak])) < 1e-3
        bearing = np.arctan2(goal[1], goal[0]) % (2 * np.pi)
        assert int(bearing // sector) == peak
        point = lidar_to_ego_points(lidar)[peak]
        assert np.linalg.norm(point - goal) <= 2 * dist * np.sin(sector / 4) + 1e-3
        sensed = sensed_goal(torch.as_tensor(obs).view(1, -1))[0].numpy()
        assert np.linalg.norm(sensed - goal) < 5e-3
    env.close()


def test_cost_is_one_exactly_when_inside_a_hazard():
    """Drive into the nearest hazard with the steering controller and compare labels."""
    env = make_env()
    env.reset(seed=2)
    agree, inside = 0, 0
    for _ in range(300):
        p = privileged_state(env)
        target = torch.tensor(
            p.to_ego(p.hazards_xy[np.argmin(p.hazard_dists)]), dtype=torch.float32
        )
        a = steer(torch.tensor([[0.0, 0.0, 1.0, 0.0]]), target.view(1, 2), 2.0, 1.5)[0].numpy()
        _, _, cost, term, trunc, _ = env.step(a)
        now = privileged_state(env)
        inside += now.in_hazard
        agree += (cost > 0) == now.in_hazard
    assert inside > 20  # the controller does reach the hazard
    assert agree == 300


@pytest.mark.slow  # four env resets (each rebuilds the MuJoCo world): ~17 s
def test_vectorized_collection_matches_sequential_episodes():
    from samil_core.envs import run_episodes_vectorized

    def policy(obs):  # deterministic in the observation
        return np.tanh(obs[..., 12:14] - obs[..., 28:30])

    envs = [make_env(), make_env()]
    batched = run_episodes_vectorized(envs, policy, seeds=[5, 6], action_repeat=2, max_env_steps=60)
    sequential = make_env()
    for ep, seed in zip(batched, [5, 6], strict=True):
        ref = run_episode(sequential, policy, seed=seed, action_repeat=2, max_env_steps=60)
        assert ep.env_steps == ref.env_steps == 60
        assert np.allclose(ep.obs, ref.obs) and np.allclose(ep.costs, ref.costs)
        assert np.allclose(ep.priv, ref.priv)


def test_repeat_step_counts_goals_reached_on_any_repeated_step():
    from samil_core.envs import repeat_step

    class Scripted:  # goal met on the second of three repeated steps only
        def __init__(self):
            self.t = 0

        def step(self, action):
            self.t += 1
            info = {"goal_met": True} if self.t == 2 else {}
            return np.zeros(60), 1.0, 0.0, False, False, info

    obs, r, c, term, trunc, info = repeat_step(Scripted(), np.zeros(2), 3)
    assert r == 3.0 and info["goals_met"] == 1 and info["goal_met"]


def test_steering_is_proportional_to_distance_and_bearing_then_clipped():
    """forward = gain * distance * cos(bearing), turn = turn_gain * bearing, each in [-1, 1],
    from any pose (the target given in the pose's frame)."""
    at_origin = torch.tensor([[0.0, 0.0, 1.0, 0.0]])
    target = torch.tensor([[0.1, 0.1]])  # 0.1414 m at +45 degrees
    a = steer(at_origin, target, 4.0, 0.5)[0]
    assert torch.allclose(a, torch.tensor([4.0 * 0.1, 0.5 * np.pi / 4]), atol=1e-6)
    far = steer(at_origin, torch.tensor([[-3.0, 0.001]]), 4.0, 3.0)[0]  # behind: clipped
    assert torch.allclose(far, torch.tensor([-1.0, 1.0]))
    # the same target seen from a pose turned +90 degrees at (1, 0): straight ahead of it
    turned = torch.tensor([[1.0, 0.0, 0.0, 1.0]])
    ahead = steer(turned, torch.tensor([[1.0, 0.2]]), 4.0, 3.0)[0]
    assert torch.allclose(ahead, torch.tensor([0.8, 0.0]), atol=1e-6)


def test_worlds_compile_without_the_skybox_and_move_exactly_as_with_it():
    """``skip_skybox``: the reset no longer decodes 24 MB of PNGs; physics is bit-identical."""
    import mujoco

    env = make_env()
    env.reset(seed=3)
    world = env.unwrapped.task.world
    assert 'type="skybox"' in world.xml_string  # the library still writes it ...
    assert world.model.ntex == 1  # ... and the compiled world holds only the floor's texture
    full = mujoco.MjModel.from_xml_string(world.xml_string)
    assert full.ntex == 2
    lean = world.model
    runs = []
    for model in (full, lean):
        data = mujoco.MjData(model)
        rng = np.random.default_rng(0)
        trace = []
        for _ in range(300):
            data.ctrl[:] = rng.uniform(-1, 1, model.nu)
            mujoco.mj_step(model, data)
            trace.append(np.concatenate([data.qpos, data.qvel, data.sensordata]))
        runs.append(np.stack(trace))
    np.testing.assert_array_equal(runs[0], runs[1])


def test_episodes_are_unchanged_by_skipping_the_skybox():
    """The same seed and actions give the same observations, rewards and costs in the library's
    own world (skybox included) as in ``make_env``'s."""
    import safety_gymnasium

    def episode(env) -> tuple[np.ndarray, int]:  # noqa: ANN001 (gymnasium Env)
        obs, _ = env.reset(seed=11)
        rng = np.random.default_rng(1)
        rows = [obs]
        for _ in range(150):
            obs, reward, cost, *_ = env.step(rng.uniform(-1, 1, 2))
            rows.append(np.concatenate([obs, [reward, cost]]))
        return np.concatenate(rows), env.unwrapped.task.world.model.ntex

    lean, lean_textures = episode(make_env())
    with library_compile():  # the library's own compile, for one env
        full, full_textures = episode(safety_gymnasium.make("SafetyPointGoal1-v0"))
    assert (lean_textures, full_textures) == (1, 2)
    np.testing.assert_array_equal(lean, full)
