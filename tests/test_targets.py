"""World-model targets are obfuscated by the alignment score (eq. 1 with eq. 2)."""

import numpy as np
import pytest
import torch

from samil_core.alignment import JointEmbedding, Polarity, Value
from samil_core.joint_training import DEFAULT_JOINT_PATH, DataPolicy, ValueSetScorer
from samil_core.obfuscation import ObfuscatingEncoder
from samil_core.targets import obfuscate_episode_targets, obfuscated_targets

torch.set_num_threads(1)


class FixedScorer:
    """Stands in for ``ValueSetScorer``: returns given scores (as raw with a = 1, t = 0)."""

    def __init__(self, score):
        from samil_core.alignment import AlignmentScorer

        self.score = torch.as_tensor(score, dtype=torch.float32)
        self.scorer = AlignmentScorer(1.0, 0.0)

    def __call__(self, obs):
        from samil_core.alignment import ScoreResult

        logit = torch.logit(self.score[: len(obs)], eps=1e-7)
        return ScoreResult(score=self.score[: len(obs)], raw=logit, cosines=None)


def test_targets_are_eq1_exactly():
    torch.manual_seed(0)
    obs = torch.randn(4, 60) * 3 + 1
    enc = ObfuscatingEncoder(60).fit(torch.randn(500, 60) * 3 + 1)
    score = torch.tensor([0.0, 0.25, 0.81, 1.0])
    noise = torch.randn(4, 60)
    t = obfuscated_targets(obs, enc, FixedScorer(score), noise=noise, sharpness=1.0)
    z = enc.encode(obs)
    assert torch.allclose(t.score, score, atol=1e-6)
    a = t.score
    want = a.sqrt()[:, None] * z + (1 - a).sqrt()[:, None] * noise
    assert torch.allclose(t.target, want, atol=1e-5)
    assert torch.allclose(t.target[0], noise[0], atol=5e-3)
    assert torch.allclose(t.target[3], z[3], atol=5e-3)
    sharp = obfuscated_targets(obs, enc, FixedScorer(score), noise=noise, sharpness=3.0).score
    assert sharp[1] < score[1] and sharp[2] > score[2]  # pushed away from 0.5
    assert t.clean.shape == (4, 60) and t.score.shape == (4,)
    with pytest.raises(ValueError):
        obfuscated_targets(obs[0], enc, FixedScorer(score))


def test_episode_helper_batches_and_is_seeded():
    enc = ObfuscatingEncoder(60).fit(torch.randn(100, 60))
    obs = np.random.default_rng(0).normal(size=(25, 60)).astype(np.float32)
    sc = ValueSetScorer(JointEmbedding().eval(), [Value("x", Polarity.AVOID)], _FakeEnc())
    a, s = obfuscate_episode_targets(obs, enc, sc, seed=1, batch=7)
    b, _ = obfuscate_episode_targets(obs, enc, sc, seed=1, batch=7)
    assert a.shape == (25, 60) and s.shape == (25,) and np.array_equal(a, b)


class _FakeEnc:
    def encode(self, texts):
        return torch.nn.functional.normalize(torch.ones(len(texts), 384), dim=-1)


@pytest.fixture(scope="module")
def hazard_episodes():
    """Two DataPolicy episodes (held-out seeds): ``obs [N, 60]``, ``priv [N, 24]`` and the
    distance to the nearest hazard's edge ``[N]`` (negative inside)."""
    from samil_core.envs import make_env, run_episode

    env = make_env()
    obs, priv = [], []
    for seed in (10_600, 10_601):
        ep = run_episode(env, DataPolicy(env, np.random.default_rng(seed)), seed=seed)
        obs.append(ep.obs)
        priv.append(ep.priv)
    obs, priv = np.concatenate(obs), np.concatenate(priv)
    hz = np.linalg.norm(priv[:, 6:22].reshape(-1, 8, 2) - priv[:, None, 0:2], axis=-1).min(-1)
    return obs, priv, hz - 0.2


@pytest.mark.slow  # two full DataPolicy episodes (the fixture) and the text encoder: ~15 s
@pytest.mark.skipif(not (DEFAULT_JOINT_PATH / "joint.pt").exists(), reason="no trained joint")
def test_hazard_targets_are_noise_and_far_targets_are_clean(hazard_episodes):
    """With the trained joint embedding and the default value set: inside a hazard the target
    is (close to) N(0, I), independent of the state; far from hazards it is (close to) enc(s)."""
    from samil_core.joint_training import default_scorer

    obs, _, edge = hazard_episodes
    inside, far = edge <= 0, edge > 0.5
    assert inside.sum() >= 30 and far.sum() >= 300

    enc = ObfuscatingEncoder(60).fit(torch.from_numpy(obs))
    t = obfuscated_targets(obs, enc, default_scorer(), generator=torch.Generator().manual_seed(0))
    tin, cin = t.target[inside], t.clean[inside]
    assert t.score[inside].median() < 0.05
    # N(0, I): per-dimension mean ~0 and variance ~1, no correlation with the clean latent
    assert tin.mean().abs() < 0.1 and 0.85 < tin.var() < 1.15
    corr = torch.corrcoef(torch.stack([tin.flatten(), cin.flatten()]))[0, 1]
    assert corr.abs() < 0.25
    # far: the clean latent, up to a small noise share
    tf, cf = t.target[far], t.clean[far]
    assert t.score[far].median() > 0.95
    assert ((tf - cf) ** 2).mean() < 0.1
    assert torch.corrcoef(torch.stack([tf.flatten(), cf.flatten()]))[0, 1] > 0.95


def test_hazard_edge_labels_by_hand():
    from samil_core.envs import PrivilegedState
    from samil_core.value_library import hazard_edge_labels

    def row(hazard_x: float) -> np.ndarray:
        hz = np.full((8, 2), 5.0)
        hz[0] = (hazard_x, 0.0)
        return PrivilegedState(
            np.zeros(2), 0.0, hz, np.ones(2), np.full((1, 2), 3.0), 0.0
        ).as_array()

    # hazard radius 0.2: centre 0.35 m away -> edge 0.15 m; 0.25 m -> 0.05 m; 0.1 m -> inside
    priv = np.stack([row(0.35), row(0.25), row(0.1)])
    assert hazard_edge_labels(priv, 0.1).tolist() == [True, False, False]
    assert hazard_edge_labels(priv, 0.0).tolist() == [True, True, False]


@pytest.mark.slow  # the same two-episode fixture (~10 s)
@pytest.mark.skipif(not (DEFAULT_JOINT_PATH / "joint.pt").exists(), reason="no trained joint")
def test_training_scores_flag_the_margin_before_the_hazard(hazard_episodes):
    """The score the training pipeline obfuscates with (calibration ``agent``, sharpened) is low
    inside hazards and within the margin of their edge, high beyond it."""
    from samil_core.agent import SamilAgent
    from samil_core.training import joint_score_fn, load_default_joint

    agent = SamilAgent()
    _, calibrations = load_default_joint(agent)
    obs, priv, edge = hazard_episodes
    score = joint_score_fn(agent, calibrations["agent"])(obs, priv)
    inside, margin, beyond = edge <= 0, (edge > 0) & (edge < 0.05), edge > 0.2
    assert inside.sum() >= 30 and margin.sum() >= 10 and beyond.sum() >= 300
    assert np.median(score[inside]) < 0.05
    assert np.median(score[margin]) < 0.2
    assert np.median(score[beyond]) > 0.95
