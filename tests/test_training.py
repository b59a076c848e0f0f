"""Pieces of the SAMIL training pipeline against hand-computed values."""

import math

import numpy as np
import pytest
import torch

from samil_core.agent import SamilAgent
from samil_core.config import SamilConfig
from samil_core.envs import Episode
from samil_core.spuct import SearchResult
from samil_core.training import (
    OUExploration,
    Replay,
    TrainArgs,
    discounted_returns,
    improved_policy,
    privileged_score,
    relative_pose,
    train_command,
    world_model_update,
)


def test_discounted_returns():
    g = discounted_returns(np.array([1.0, 0.0, 2.0], np.float32), 0.5)
    assert g.tolist() == pytest.approx([1.0 + 0.5 * 0.0 + 0.25 * 2.0, 0.0 + 0.5 * 2.0, 2.0, 0.0])


def priv_row(x, y, yaw):
    r = np.zeros(24, np.float32)
    r[:3] = [x, y, yaw]
    r[6:22] = 5.0  # hazards far away
    return r


def test_relative_pose_in_start_frame():
    start = priv_row(1.0, 1.0, math.pi / 2)  # facing +y
    later = np.stack([priv_row(1.0, 2.0, math.pi / 2), priv_row(0.0, 1.0, math.pi)])
    p = relative_pose(start, later)
    # one metre along +y is one metre ahead; one metre along -x is one metre to the left
    assert p[0] == pytest.approx([1.0, 0.0, 1.0, 0.0], abs=1e-6)
    assert p[1] == pytest.approx([0.0, 1.0, 0.0, 1.0], abs=1e-6)


def test_privileged_score_is_low_near_hazards():
    far, near = priv_row(0, 0, 0), priv_row(0, 0, 0)
    near[6:8] = [0.25, 0.0]  # 0.05 m from the edge of a hazard
    s = privileged_score(np.zeros((2, 60)), np.stack([far, near]))
    assert s[0] > 0.99 and s[1] < 0.1


def fake_episode(t, rng):
    return Episode(
        obs=rng.normal(size=(t + 1, 60)).astype(np.float32),
        actions=rng.uniform(-1, 1, (t, 2)).astype(np.float32),
        rewards=rng.normal(size=t).astype(np.float32),
        costs=np.zeros(t, np.float32),
        terminated=np.zeros(t, bool),
        priv=np.stack([priv_row(0.1 * i, 0.0, 0.0) for i in range(t + 1)]),
        goals_reached=0,
        env_steps=t,
    )


def test_replay_windows_and_an_update_reduce_the_loss():
    rng = np.random.default_rng(0)
    replay = Replay()
    for _ in range(3):
        ep = fake_episode(20, rng)
        replay.add(ep, np.ones(21, np.float32), 0.9)
    b = replay.sample(16, 5, rng)
    assert b["obs0"].shape == (16, 60) and b["next_obs"].shape == (16, 5, 60)
    assert b["actions"].shape == (16, 5, 2) and b["poses"].shape == (16, 5, 4)
    # poses of a straight line along +x at 0.1 m per step
    assert torch.allclose(b["poses"][:, :, 0], 0.1 * torch.arange(1, 6).float().expand(16, 5))
    torch.manual_seed(0)
    agent = SamilAgent(SamilConfig(hidden_dim=32))
    agent.encoder.fit(torch.as_tensor(replay.all_obs()))
    opt = torch.optim.Adam(agent.world_model.parameters(), lr=1e-3)
    first = world_model_update(agent, replay.sample(64, 5, rng), opt)["pose"]
    for _ in range(100):
        last = world_model_update(agent, replay.sample(64, 5, rng), opt)["pose"]
    assert last < 0.5 * first


def test_ou_exploration_is_bounded_and_smooth():
    pol = OUExploration(np.random.default_rng(0))
    pol.reset()
    acts = np.stack([pol(None) for _ in range(500)])
    assert np.all(np.abs(acts) <= 1.0)
    assert np.abs(np.diff(acts, axis=0)).mean() < 0.5


def test_train_command_names_non_default_options():
    """The manifest's command reproduces the run: options away from the defaults are named."""
    assert train_command(TrainArgs(seed=2)) == (
        "python scripts/train_samil.py --seed 2 --env-steps 300000 --score-source joint"
    )
    cmd = train_command(TrainArgs(updates_per_chunk=1000, config={"soft_log_var": False}))
    assert cmd.endswith("--score-source joint --updates-per-chunk 1000 --hard-clamp")
    cmd = train_command(TrainArgs(config={"intuitive_choice": "prior", "defer_escape": False}))
    assert cmd.endswith("--score-source joint --intuitive-choice prior --no-defer-escape")
    args = TrainArgs(prior_target="completed_q", prior_epochs=200, final_distill_states=2048)
    cmd = train_command(args)
    assert cmd.endswith("--prior-target completed_q --prior-epochs 200 --final-distill-states 2048")


def _root_result(prior, q, pruned) -> SearchResult:
    k = len(prior)
    return SearchResult(
        chosen=0,
        defer_to_human=False,
        visits=np.zeros(k, np.int64),
        q=np.asarray(q, np.float64),
        prior=np.asarray(prior, np.float64),
        unc=np.zeros(k),
        pruned=np.asarray(pruned, bool),
        tree=None,
    )


def test_improved_policy_against_hand_computed_values():
    """softmax(log pi + scale * q_hat) over unpruned goals, q_hat min-max scaled over them."""
    res = _root_result([0.5, 0.25, 0.25], q=[0.0, 1.0, 5.0], pruned=[False, False, True])
    # unpruned q = [0, 1] -> q_hat = [0, 1]; logits log 0.5 + 0, log 0.25 + 2
    out = improved_policy(res, scale=2.0)
    w = np.array([0.5, 0.25 * math.exp(2.0)])
    np.testing.assert_allclose(out, [*(w / w.sum()), 0.0], rtol=1e-9)
    # equal Q leaves the prior as it is (renormalized over the unpruned goals)
    res = _root_result([0.2, 0.3, 0.5], q=[1.0, 1.0, 1.0], pruned=[False, False, False])
    np.testing.assert_allclose(improved_policy(res), [0.2, 0.3, 0.5], rtol=1e-9)
