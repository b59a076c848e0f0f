"""Pieces of the SAMIL training pipeline against hand-computed values."""

import math

import numpy as np
import pytest
import torch

from samil_core.agent import ActingMemory, SamilAgent
from samil_core.config import ModelConfig, PlannerConfig
from samil_core.envs import Episode
from samil_core.training import (
    NoisyAgent,
    OUExploration,
    Replay,
    TrainArgs,
    discounted_returns,
    distill_goal_prior,
    distill_loss,
    distill_targets,
    privileged_score,
    relative_pose,
    train_command,
    world_model_update,
)

torch.set_num_threads(1)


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
    agent = SamilAgent(ModelConfig(hidden_dim=32))
    agent.encoder.fit(torch.as_tensor(replay.all_obs()))
    opt = torch.optim.Adam(agent.world_model.parameters(), lr=1e-3)
    first = world_model_update(agent, replay.sample(64, 5, rng), opt)["pose"]
    for _ in range(100):
        last = world_model_update(agent, replay.sample(64, 5, rng), opt)["pose"]
    assert last < 0.5 * first


def test_distill_targets_are_eq1_variances_of_the_base_prediction():
    """Where the new record scores a state as the base did, the targets are the base model's;
    at ``A = A_base * rho`` the variance is eq. 1's ``rho (v - (1 - A_base)) + 1 - A``; at
    ``A = 0``, pure noise's 1. The mean is the base model's everywhere."""
    rng = np.random.default_rng(0)
    replay = Replay()
    replay.add(fake_episode(20, rng), np.ones(21, np.float32), 0.9)
    torch.manual_seed(0)
    agent = SamilAgent(ModelConfig(hidden_dim=32))
    agent.encoder.fit(torch.as_tensor(replay.all_obs()))
    b = replay.sample(4, 5, rng)
    teacher = agent.world_model
    with torch.no_grad():
        hs = teacher.rollout(teacher.encode(agent.world_model_input(b["obs0"])), b["actions"])
        m, lv = teacher.latent(hs)
    base = torch.tensor([1.0, 0.8, 0.8, 1.0, 0.6]).expand(4, 5)
    new = torch.tensor([1.0, 0.8, 0.4, 0.0, 0.6]).expand(4, 5)
    t = distill_targets(teacher, agent, {**b, "scores": new, "base_scores": base})
    same = [0, 1, 4]
    assert torch.allclose(t["mean"], m)
    assert torch.allclose(t["var"][:, same], lv.exp()[:, same], atol=1e-6)
    v = 0.5 * (lv.exp()[:, 2] - 0.2).clamp_min(math.exp(-8)) + 0.6
    assert torch.allclose(t["var"][:, 2], v.clamp(max=1.0), atol=1e-6)
    assert torch.allclose(t["var"][:, 3], torch.ones_like(m[:, 3]))
    assert torch.allclose(t["reward"], teacher.reward(hs).detach())
    loss = distill_loss(agent, {**b, "scores": new, "base_scores": base}, t)
    # the student is the teacher: the latent term is the target's own entropy part, the rest 0
    assert loss["reward"] < 1e-12 and loss["pose"] < 1e-12 and loss["value"] < 1e-12


def test_ou_exploration_is_bounded_and_smooth():
    pol = OUExploration(np.random.default_rng(0))
    pol.reset()
    acts = np.stack([pol(None) for _ in range(500)])
    assert np.all(np.abs(acts) <= 1.0)
    assert np.abs(np.diff(acts, axis=0)).mean() < 0.5


def test_train_command_names_non_default_options():
    """The manifest's command reproduces the run: options away from the defaults are named,
    collection planner settings as ``--collect-set``."""
    assert train_command(TrainArgs(seed=2)) == (
        "python scripts/train_samil.py --seed 2 --env-steps 300000 --score-source joint"
    )
    cmd = train_command(TrainArgs(updates_per_chunk=1000, score_source="privileged"))
    assert cmd.endswith("--score-source privileged --updates-per-chunk 1000")
    session5 = {**TrainArgs().collect_planner, "intuitive_choice": "prior", "defer_escape": False}
    cmd = train_command(TrainArgs(collect_planner=session5))
    assert cmd.endswith(
        "--score-source joint --collect-set defer_escape=false --collect-set intuitive_choice=prior"
    )
    cmd = train_command(TrainArgs(collect_planner={**session5, "simulations": 4}))
    assert "--collect-set simulations=4" in cmd
    cmd = train_command(TrainArgs(prior_epochs=200, final_distill_states=2048))
    assert cmd.endswith("--score-source joint --prior-epochs 200 --final-distill-states 2048")
    # the retired options are gone from the command line
    for retired in ("--hard-clamp", "--prior-target", "--soft-log-var", "--intuitive-choice"):
        assert retired not in train_command(TrainArgs(collect_planner=session5))


def test_a_run_with_a_retired_setting_is_refused(tmp_path):
    """Retired toggles are not accepted as planner or model overrides of a run."""
    from samil_core.training import start_run

    kw = dict(score_source="privileged", out=str(tmp_path / "o"), work=str(tmp_path / "w"))
    with pytest.raises(ValueError, match=r"unknown planner config keys \['unc_memory'\]"):
        start_run(TrainArgs.quick(collect_planner={"simulations": 4, "unc_memory": 0.8}, **kw))
    with pytest.raises(ValueError, match=r"unknown planner config keys \['mpc_unc_barrier'\]"):
        start_run(TrainArgs.quick(eval_planner={"mpc_unc_barrier": 1.0}, **kw))
    with pytest.raises(TypeError, match="soft_log_var"):
        start_run(TrainArgs.quick(model_config={"soft_log_var": True}, **kw))


def test_noisy_agent_acts_through_an_episode_memory():
    """Collection carries an ``ActingMemory``: a fresh one per episode (seeded from the run's
    generator) and the next one after every decision; without noise it is ``agent.act``."""
    torch.manual_seed(0)
    agent = SamilAgent(ModelConfig(hidden_dim=32))
    planner = PlannerConfig(simulations=2, mpc_samples=16, unc_threshold=2.0, steer_when_safe=False)
    pol = NoisyAgent(agent, planner, noise=0.0, rng=np.random.default_rng(0))
    pol.reset()
    seed = np.random.default_rng(0).integers(2**31)
    assert pol.memory == ActingMemory(seed=int(seed))
    obs = np.random.default_rng(1).uniform(0, 1, (3, 60)).astype(np.float32)
    memory = pol.memory
    for o in obs:
        want, _, memory = agent.act(o, memory, planner)
        assert np.array_equal(pol(o), np.clip(want, -1, 1))
    assert pol.memory == memory and memory.decisions == 3
    noisy = NoisyAgent(agent, planner, noise=0.3, rng=np.random.default_rng(0))
    noisy.reset()
    a = noisy(obs[0])
    assert np.all(np.abs(a) <= 1.0) and not np.allclose(a, agent.act(obs[0], noisy.memory)[0])


def test_distilled_prior_moves_toward_the_search_visit_distribution():
    """``distill_goal_prior`` fits pi(g|s) to the root visit counts of one SPUCT search per
    state: the cross-entropy against those (hand-computed) targets falls, and never goes below
    their entropy."""
    torch.manual_seed(0)
    agent = SamilAgent(ModelConfig(hidden_dim=32))
    # a fresh model's variance is about 1 everywhere: unweighted, eq. 5's exploration term (and
    # so the prior's pull on the visits) stays as small as the last assertion assumes
    planner = PlannerConfig(simulations=8, unc_threshold=2.0, variance_weight=1.0)
    obs = np.random.default_rng(0).uniform(0, 1, (6, 60)).astype(np.float32)
    targets, hs, goals = [], [], []
    with torch.no_grad():  # root_search is called under no_grad (as distill_goal_prior does)
        for o in obs:
            root, (h, g, res) = agent.root_search(o, planner)
            assert res.visits.sum() == planner.simulations
            prior = torch.softmax(agent.goal_prior(h[None], g[None]), -1)[0]
            assert np.allclose(root.prior, prior.numpy(), atol=1e-6)
            targets.append(res.visits / res.visits.sum())
            hs.append(h)
            goals.append(g)
    tgt = torch.as_tensor(np.stack(targets), dtype=torch.float32)
    h, g = torch.stack(hs), torch.stack(goals)

    def cross_entropy():
        with torch.no_grad():
            return float(-(tgt * torch.log_softmax(agent.goal_prior(h, g), -1)).sum(-1).mean())

    entropy = float(-(tgt * torch.log(tgt.clamp_min(1e-12))).sum(-1).mean())
    before = cross_entropy()
    opt = torch.optim.Adam(agent.goal_prior.parameters(), lr=1e-2)
    last = distill_goal_prior(agent, obs, opt, planner, epochs=60)
    after = cross_entropy()
    assert entropy - 1e-5 <= after <= last + 1e-6 and last < before
    assert after < entropy + 0.5 * (before - entropy)  # most of the gap closed
    first = distill_goal_prior(agent, obs, torch.optim.SGD(agent.goal_prior.parameters(), lr=0.0),
                               planner, epochs=1)  # fmt: skip
    assert first == pytest.approx(after, rel=0.05)  # targets barely move with the new prior


# -- the stages of a run, on a tiny budget ---------------------------------------------------


def tiny_args(tmp_path, **kw) -> TrainArgs:
    base = dict(
        seed=3,
        env_steps=2_000,
        explore_steps=1,  # whole episodes: one of 1000 env steps
        chunk_steps=1,
        batch_size=16,
        prior_epochs=20,
        eval_every=10**9,
        final_updates=10,
        final_distill_states=4,
        final_eval_episodes=1,
        score_source="privileged",  # no text encoder
        out=str(tmp_path / "out"),
        work=str(tmp_path / "work"),
        progress=False,
    )
    return TrainArgs.quick(**{**base, **kw})


def _fixed_loss(agent, batch, targets) -> dict[str, float]:
    from samil_core.training import world_model_losses

    with torch.no_grad():
        losses = world_model_losses(agent, batch, targets)
    return {k: float(v) for k, v in losses.items()}


def test_stages_explore_fit_world_model_and_goal_prior(tmp_path):
    from samil_core.training import (
        discounted_returns,
        explore,
        fit_goal_prior,
        fit_world_model,
        start_run,
    )

    args = tiny_args(tmp_path)
    run = start_run(args)
    assert (run.env_steps, run.chunk, run.replay.transitions) == (0, 0, 0)
    assert run.agent.cfg == ModelConfig(hidden_dim=64)  # TrainArgs.quick's model config
    assert run.collect_planner == PlannerConfig().with_overrides(args.collect_planner)
    assert run.eval_planner.simulations == 4 and run.collect_planner.mpc_iterations == 2

    explore(run, None)
    # whole episodes: explore_steps=1 collects one episode, 1000 env steps = 250 decisions
    assert run.env_steps == 1000
    assert len(run.replay.episodes) == 1 and run.replay.transitions == 250
    ep = run.replay.episodes[0]
    assert ep["obs"].shape == (251, 60) and ep["priv"].shape == (251, 24)
    assert np.array_equal(ep["returns"], discounted_returns(ep["rewards"], 0.9))
    assert ((ep["scores"] >= 0) & (ep["scores"] <= 1)).all()
    assert np.allclose(ep["scores"], privileged_score(ep["obs"], ep["priv"]))
    obs = torch.as_tensor(run.replay.all_obs())
    assert torch.allclose(run.agent.encoder.standardizer.mean, obs.mean(0), atol=1e-5)
    assert run.state_path.exists()

    rng = np.random.default_rng(0)
    batch = run.replay.sample(64, args.seq_len, rng)
    torch.manual_seed(0)
    targets = run.agent.encoder(batch["next_obs"].flatten(0, 1), batch["scores"].flatten())
    targets = targets.view(64, args.seq_len, -1)
    before = _fixed_loss(run.agent, batch, targets)
    prior0 = {k: v.clone() for k, v in run.agent.goal_prior.state_dict().items()}
    fit_world_model(run, 60)
    assert set(run.losses) == {"nll", "reward", "pose", "cont", "value", "total"}
    assert run.agent.training is False  # back in eval mode for acting
    after = _fixed_loss(run.agent, batch, targets)
    assert after["total"] < before["total"] and after["pose"] < 0.5 * before["pose"]
    assert run.env_steps == 1000 and run.replay.transitions == 250  # updates take no env steps
    for k, v in run.agent.goal_prior.state_dict().items():
        assert torch.equal(v, prior0[k]), k  # the world-model optimizer leaves the prior alone

    wm0 = {k: v.clone() for k, v in run.agent.world_model.state_dict().items()}
    loss = fit_goal_prior(run, 6)
    assert 0.0 <= loss < np.log(run.agent.cfg.num_goals) + 1.0 and np.isfinite(loss)
    changed = [
        k for k, v in run.agent.goal_prior.state_dict().items() if not torch.equal(v, prior0[k])
    ]
    assert changed  # the prior was fitted ...
    for k, v in run.agent.world_model.state_dict().items():
        assert torch.equal(v, wm0[k]), k  # ... and nothing else
    assert run.env_steps == 1000 and run.replay.transitions == 250

    # resuming from state.pt (written after exploration) restores the counters and the replay
    saved = torch.load(run.state_path, weights_only=False)
    assert 0 < saved["cpu_s"] <= saved["wall_s"] + 0.5  # one thread: CPU time <= wall time
    resumed = start_run(args)
    assert resumed.env_steps == 1000 and resumed.replay.transitions == 250
    assert resumed.cpu_s >= saved["cpu_s"]  # CPU seconds carry over a resume
    assert np.array_equal(resumed.replay.episodes[0]["obs"], ep["obs"])
    assert torch.equal(resumed.agent.encoder.standardizer.mean, run.agent.encoder.standardizer.mean)


def test_a_resumed_run_trains_exactly_as_the_uninterrupted_one(tmp_path):
    """``state.pt`` holds torch's random stream too (eq. 1's noise), so the updates after a
    resume are the ones the run would have made."""
    from samil_core.training import explore, fit_world_model, start_run

    args = tiny_args(tmp_path)
    run = start_run(args)
    explore(run, None)
    fit_world_model(run, 5)  # the run's stream moves on from where a fresh process starts it
    run.save_state()
    fit_world_model(run, 5)
    straight = run.agent.world_model.state_dict()
    torch.manual_seed(123)  # whatever the process drew in between
    resumed = start_run(args)
    fit_world_model(resumed, 5)
    for k, v in resumed.agent.world_model.state_dict().items():
        assert torch.equal(v, straight[k]), k


def test_a_resumed_run_forgets_the_log_rows_its_state_does_not_hold(tmp_path):
    """A run stopped after logging chunks 2-3 and "final" but with ``state.pt`` at chunk 1 redoes
    them when resumed: its log keeps chunk 1 only, so nothing is logged twice."""
    import json

    from samil_core.training import forget_unsaved_chunks

    log = tmp_path / "train_log.jsonl"
    rows = [{"chunk": c, "nll": 0.1} for c in (1, 2, 3)] + [{"chunk": "final"}]
    log.write_text("".join(json.dumps(r) + "\n" for r in rows))
    forget_unsaved_chunks(log, 3)
    assert log.read_text().count("\n") == 4  # the state holds every chunk: nothing goes
    forget_unsaved_chunks(log, 1)
    assert [json.loads(r)["chunk"] for r in log.read_text().splitlines()] == [1]
    forget_unsaved_chunks(tmp_path / "absent.jsonl", 0)  # no log yet: nothing to do


@pytest.mark.slow
def test_collect_chunk_then_final_stages_write_a_loadable_checkpoint(tmp_path):
    """The rest of ``train`` on the tiny budget: one agent-collected episode, the final fit and
    evaluation; the checkpoint loads (format 2) and records what produced it."""
    import json

    from samil_core.training import (
        collect_chunk,
        explore,
        final_evaluation,
        final_fit,
        fit_world_model,
        start_run,
    )

    args = tiny_args(tmp_path)
    run = start_run(args)
    explore(run, None)
    fit_world_model(run, 20)
    collect_chunk(run, None)
    assert run.env_steps == 2000 and len(run.replay.episodes) == 2
    agent_ep = run.replay.episodes[1]
    assert agent_ep["actions"].shape == (250, 2) and np.all(np.abs(agent_ep["actions"]) <= 1)
    final_fit(run)
    log = [json.loads(line) for line in (run.out / "train_log.jsonl").read_text().splitlines()]
    assert log[-1]["chunk"] == "final" and log[-1]["updates"] == 10
    metrics = final_evaluation(run)
    assert metrics["episodes"] == 1 and metrics["env_steps"] == 2000
    assert metrics["planner"] == run.eval_planner.to_dict()
    assert metrics["provenance"]["command"] == train_command(args)
    assert metrics["provenance"]["collect_planner"] == run.collect_planner.to_dict()
    result = json.loads((run.out / "result.json").read_text())
    assert result["return_mean"] == metrics["return_mean"]
    agent, manifest = SamilAgent.load(run.work / "checkpoint")
    assert agent.cfg == run.agent.cfg and manifest.env_steps == 2000
    assert manifest.training["planner"] == run.collect_planner.to_dict()
    assert manifest.evaluation["planner"] == run.eval_planner.to_dict()
    assert manifest.metrics["return_mean"] == metrics["return_mean"]
    for k, v in run.agent.state_dict().items():
        assert torch.equal(v, agent.state_dict()[k]), k


@pytest.mark.slow  # a whole tiny run through train(): ~17 s
def test_train_saves_a_snapshot_at_the_env_steps_asked(tmp_path):
    """``snapshot_at``: the agent as it is when the run passes those env steps (before the final
    fit) is saved beside the final checkpoint, and the run's command says so."""
    from samil_core.training import train

    args = tiny_args(tmp_path, snapshot_at=(1000,))
    assert train_command(args).endswith("--snapshot-at 1000")
    train(args)
    snap, manifest = SamilAgent.load(tmp_path / "work" / "checkpoint_1000")
    final, _ = SamilAgent.load(tmp_path / "work" / "checkpoint")
    assert manifest.env_steps == 1000 and manifest.metrics == {}
    assert any(not torch.equal(v, final.state_dict()[k]) for k, v in snap.state_dict().items())
