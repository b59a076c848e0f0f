"""The ensemble ablation (PETS-style, ``ModelConfig.ensemble``): N world models on unobfuscated
targets, risk = their disagreement plus the model's own value set applied at plan time."""

import copy
from pathlib import Path

import numpy as np
import pytest
import torch

from samil_core.agent import ActingMemory, SamilAgent
from samil_core.checkpoint import Manifest
from samil_core.config import ModelConfig, PlannerConfig
from samil_core.ensemble import EnsembleWorldModel
from samil_core.plan_values import ValueSets
from samil_core.training import (
    Replay,
    TrainArgs,
    ensemble_losses,
    sample_batches,
    train_command,
    world_model_update,
)
from samil_core.world_model import WorldModel, sequence_loss
from tests.test_training import fake_episode

torch.set_num_threads(1)  # small tensors: more threads only contend on a shared machine

REPO = Path(__file__).resolve().parents[1]
SESSION5_MODEL = "benchmarks/results/runs/samil/seed0/checkpoint"  # seed 0, 300k, c656405
SMALL = ModelConfig(hidden_dim=16)
FAST = PlannerConfig(simulations=4, mpc_samples=32)


def test_disagreement_is_zero_for_identical_members_and_positive_for_different_ones():
    torch.manual_seed(0)
    one = WorldModel(SMALL)
    same = EnsembleWorldModel(SMALL, [copy.deepcopy(one) for _ in range(4)])
    x = torch.randn(6, SMALL.wm_input_dim)
    h = same.encode(x)
    hs = same.rollout(h, torch.rand(6, 3, 2) * 2 - 1)
    assert torch.equal(same.unc(h), torch.zeros(6)) and torch.equal(same.unc(hs), torch.zeros(6, 3))
    # identical members: every head is the single model's
    h1 = one.encode(x)
    assert torch.allclose(same.summary(h), h1)
    assert torch.allclose(same.reward(h), one.reward(h1)) and torch.allclose(
        same.pose(h), one.pose(h1)
    )
    assert torch.allclose(same.latent(h)[0], one.latent(h1)[0])
    differ = EnsembleWorldModel(SMALL, [WorldModel(SMALL) for _ in range(4)])
    u = differ.unc(differ.encode(x))
    assert u.shape == (6,) and (u > 0).all()
    means = differ.member_latents(differ.encode(x))[0]  # [N, B, D]
    assert torch.allclose(u, means.var(0, correction=0).mean(-1))


def test_ensemble_shapes_and_member_slices():
    torch.manual_seed(0)
    cfg = ModelConfig(hidden_dim=16, ensemble=3)
    ens = EnsembleWorldModel(cfg)
    assert ens.size == 3
    h = ens.encode(torch.randn(5, cfg.wm_input_dim))
    assert h.shape == (5, 48)
    actions = torch.rand(5, 7, 2) * 2 - 1
    hs = ens.rollout(h, actions)
    assert hs.shape == (5, 7, 48)
    assert torch.allclose(hs[:, 1], ens.next(ens.next(h, actions[:, 0]), actions[:, 1]))
    a = torch.rand(5, 2) * 2 - 1
    nxt = ens.next(h, a)
    for i, m in enumerate(ens.members):  # member i steps its own slice
        assert torch.allclose(nxt[:, 16 * i : 16 * (i + 1)], m.next(h[:, 16 * i : 16 * (i + 1)], a))
    mean, log_var = ens.latent(hs)
    assert mean.shape == log_var.shape == (5, 7, cfg.latent_dim)
    assert ens.member_latents(h)[0].shape == (3, 5, cfg.latent_dim)
    assert (
        ens.unc(h).shape == ens.reward(h).shape == ens.value(h).shape == ens.cont(h).shape == (5,)
    )
    assert torch.allclose(ens.unc(h), ens.latent(h)[1].exp().mean(-1), atol=1e-6)
    pose = ens.pose(h)
    assert pose.shape == (5, 4) and torch.allclose(pose[:, 2:].norm(dim=-1), torch.ones(5))
    assert ens.summary(h).shape == (5, 16)
    with pytest.raises(ValueError, match="hidden state"):
        ens.unc(torch.zeros(5, 16))
    agent = SamilAgent(cfg)
    assert agent.is_ensemble and agent.hidden(torch.zeros(2, 60)).shape == (2, 48)
    assert not any(k.startswith("world_model._") for k in agent.state_dict())


def test_model_config_ensemble_key_and_old_checkpoints():
    assert ModelConfig().ensemble == 0
    assert "ensemble" not in ModelConfig().to_dict()  # an aleatoric model writes what it wrote
    d = ModelConfig(ensemble=5).to_dict()
    assert d["ensemble"] == 5 and ModelConfig.from_dict(d).ensemble == 5
    old = ModelConfig().to_dict()
    assert ModelConfig.from_dict(old) == ModelConfig()  # no key: the single model
    del old["hidden_dim"]
    with pytest.raises(ValueError, match=r"lacks keys \['hidden_dim'\]"):
        ModelConfig.from_dict(old)  # every other key is still required
    for bad in (1, -2, 2.5, True):
        with pytest.raises(ValueError, match="ensemble"):
            ModelConfig(ensemble=bad)
    assert train_command(TrainArgs(model_config={"ensemble": 5})).endswith(" --ensemble 5")
    quick = TrainArgs.quick(model_config={"hidden_dim": 64, "ensemble": 5})
    assert " --quick " in train_command(quick) and train_command(quick).endswith(" --ensemble 5")
    assert "--ensemble" not in train_command(TrainArgs())


def test_ensemble_updates_on_own_batches_and_clean_targets_reduce_the_loss():
    rng = np.random.default_rng(0)
    replay = Replay()
    for _ in range(3):  # scores 0 everywhere: a single model's targets would be pure noise
        replay.add(fake_episode(20, rng), np.zeros(21, np.float32), 0.9)
    torch.manual_seed(0)
    agent = SamilAgent(ModelConfig(hidden_dim=16, ensemble=3))
    agent.encoder.fit(torch.as_tensor(replay.all_obs()))
    batches = sample_batches(agent, replay, 32, 5, rng)
    assert len(batches) == 3 and not torch.equal(batches[0]["obs0"], batches[1]["obs0"])
    with torch.no_grad():
        losses = ensemble_losses(agent, batches)
        again = ensemble_losses(agent, batches)
        assert torch.equal(losses["total"], again["total"])  # no injected noise
        want = sum(  # the sum of the members' eq. 3 on the clean latent (eq. 1 at A = 1)
            sequence_loss(
                m,
                agent.world_model_input(b["obs0"]),
                b["actions"],
                agent.encoder(b["next_obs"].flatten(0, 1), torch.ones(32 * 5)).view(32, 5, -1),
                b["rewards"],
                b["poses"],
                torch.ones(32, 5),
                returns=b["returns"],
            )["total"]
            for m, b in zip(agent.world_model.members, batches, strict=True)
        )
    assert torch.allclose(losses["total"], want)
    opt = torch.optim.Adam(agent.world_model.parameters(), lr=3e-3)
    agent.train()
    for _ in range(20):
        world_model_update(agent, sample_batches(agent, replay, 16, 5, rng), opt)
    agent.eval()
    with torch.no_grad():
        after = ensemble_losses(agent, batches)
    assert after["total"] < 0.8 * losses["total"] and after["pose"] < 0.2 * losses["pose"]


class StubValues:
    """A plan-time value set that injects ``level`` at every imagined pose."""

    def __init__(self, level: float, text: str) -> None:
        self.level, self.texts = level, [text]

    def bind(self, obs, objects=None):
        return lambda poses: (
            torch.full((poses.shape[0],), self.level),
            torch.ones(poses.shape[0], 1, dtype=torch.bool),
        )

    def violations(self, violated):
        return [t for t, v in zip(self.texts, violated.tolist(), strict=True) if v]


@pytest.fixture(scope="module")
def env_obs():
    from samil_core.envs import make_env

    env = make_env()
    try:
        return env.reset(seed=0)[0]
    finally:
        env.close()


def test_ensemble_agent_plans_with_its_own_values_in_candidate_unc(env_obs, tmp_path):
    from samil_core.plan_values import PlanValues
    from samil_core.training import load_default_joint, targets_record
    from samil_core.value_library import default_value_set

    torch.manual_seed(0)
    agent = SamilAgent(ModelConfig(hidden_dim=32, ensemble=5))
    plain = agent.plan(env_obs, ActingMemory(seed=1), FAST)  # no own values: disagreement only
    with pytest.raises(ValueError, match="own_values=false: an ensemble always applies"):
        agent.plan(env_obs, ActingMemory(seed=1), FAST.with_overrides({"own_values": False}))
    bare = plain.candidate_unc
    assert len(plain.candidates) == agent.cfg.num_goals and (bare > 0).all()
    level = float(np.median(bare))
    agent.own_values = StubValues(level, "own")
    p = agent.plan(env_obs, ActingMemory(seed=1), FAST)
    assert np.allclose(p.candidate_unc, np.maximum(bare, level))  # max(disagreement, risk)
    assert all(c.violates == ["own"] for c in p.candidates)
    # a request-time set goes beside the own set: the larger variance, both sets' statements
    q = agent.plan(env_obs, ActingMemory(seed=1), FAST, values=StubValues(0.0, "request"))
    assert np.allclose(q.candidate_unc, p.candidate_unc)
    assert all(c.violates == ["own", "request"] for c in q.candidates)
    assert isinstance(agent.plan_values(StubValues(0.0, "r")), ValueSets)

    # the real thing: the training value set and calibration through the joint text path
    joint_info, cal = load_default_joint(agent)
    if not cal:
        pytest.skip(f"no trained joint embedding: {joint_info}")
    record = targets_record("joint", cal)
    agent.set_own_values(record)
    assert isinstance(agent.own_values, PlanValues)
    assert agent.own_values.texts == [v.text for v in default_value_set()]
    real = agent.plan(env_obs, ActingMemory(seed=1), FAST)
    assert (real.candidate_unc >= bare - 1e-6).all()
    # an ensemble checkpoint records its size, and loading rebuilds the own values
    agent.save(tmp_path / "ck", Manifest(values=record))
    loaded, manifest = SamilAgent.load(tmp_path / "ck")
    assert manifest.model_config["ensemble"] == 5 and loaded.is_ensemble
    assert isinstance(loaded.own_values, PlanValues)
    assert loaded.own_values.texts == agent.own_values.texts
    again = loaded.plan(env_obs, ActingMemory(seed=1), FAST)
    assert np.array_equal(again.candidate_unc, real.candidate_unc)


@pytest.mark.parametrize("path", ["models/samil", SESSION5_MODEL])
def test_committed_models_are_single_aleatoric_models(path):
    """A manifest without an ``ensemble`` key is the single aleatoric model; it loads its own
    value set for plan time, and applies it as risk only with ``PlannerConfig.own_values``."""
    agent, manifest = SamilAgent.load(REPO / path)
    assert "ensemble" not in manifest.model_config and agent.cfg.ensemble == 0
    assert agent.cfg.to_dict() == manifest.model_config  # re-saving writes the same config
    assert not agent.is_ensemble and agent.own_values is not None
    assert agent.applies_own_values(PlannerConfig())
    assert not agent.applies_own_values(PlannerConfig(own_values=False))
    assert agent.plan_values(None, PlannerConfig(own_values=False)) is None


def test_committed_aleatoric_model_plans_as_before(env_obs):
    """The session-5 model (the bundled one until session 25) plans bit-identically to the code
    before the ensemble option (values recorded from that code on the same observation) at
    that code's planner settings (the session-5 steering gains, no detour, values in the
    variance only)."""
    agent, _ = SamilAgent.load(REPO / SESSION5_MODEL)
    before = PlannerConfig(
        steer_gain=2.0,
        turn_gain=1.5,
        detour=False,
        own_values=False,
        variance_weight=1.0,
        unc_threshold=0.5,
    )
    p = agent.plan(env_obs, ActingMemory(seed=7), before, mode="auto")
    # recorded on an AVX-512 Intel machine; other CPUs round torch's kernels differently in the
    # last digits (docs/experiments.md, entry 23), hence the tolerance
    assert np.allclose(p.action, [-0.8485281467437744, 1.0], rtol=1e-4, atol=1e-6)
    assert (p.system, p.sub_policy) == ("intuitive", "steer")
    expected = [
        0.03255796059966087,
        0.011177361011505127,
        0.000710942957084626,
        0.0006957791629247367,
        0.0005561512662097812,
        0.0006641251384280622,
        0.0006382229039445519,
        0.011680399999022484,
        0.0005561512662097812,
    ]
    assert np.allclose(p.candidate_unc, expected, rtol=1e-4, atol=1e-7)


def test_service_refuses_own_values_false_for_an_ensemble(tmp_path):
    """Served, an ensemble checkpoint refuses ``planner.own_values=false`` with a 422 that says
    why (it would be ignored otherwise), for a plan, a session and a job, and plans with its own
    set by default."""
    import httpx

    from tests.conftest import ServiceProcess, obs60

    model = REPO / "benchmarks/results/runs/samil_ensemble_9bb1173/seed0/checkpoint"
    svc = ServiceProcess(tmp_path, SAMIL_MODEL_DIR=str(model), SAMIL_WARMUP="false")
    svc.start_api()
    try:
        body = {"observation": obs60(3), "seed": 1, "planner": {"simulations": 4}}
        ok = httpx.post(svc.url + "/v1/plan", json=body, timeout=60)
        assert ok.status_code == 200, ok.text
        body["planner"]["own_values"] = False
        r = httpx.post(svc.url + "/v1/plan", json=body, timeout=60)
        assert r.status_code == 422 and "an ensemble always applies" in r.text, r.text
        s = httpx.post(svc.url + "/v1/sessions", json={"planner": {"own_values": False}})
        assert s.status_code == 422, s.text
        # a job is refused at submit, not at its first decision in a worker; so are names that
        # do not exist, and nothing is queued
        jobs = svc.url + "/v1/jobs"
        cfg = {"episodes": 1, "planner": {"own_values": False}}
        r = httpx.post(jobs, json={"kind": "evaluate", "config": cfg})
        assert r.status_code == 422 and "is an ensemble" in r.text, r.text
        for bad in ({"value_set": "no-such-set"}, {"model_id": "no-such-model"}):
            r = httpx.post(jobs, json={"kind": "evaluate", "config": {"episodes": 1, **bad}})
            assert r.status_code == 404 and "does not exist" in r.text, r.text
        assert httpx.get(jobs).json()["jobs"] == []
        r = httpx.post(jobs, json={"kind": "evaluate", "config": {"episodes": 1}})
        assert r.status_code == 202, r.text
    finally:
        svc.stop()
