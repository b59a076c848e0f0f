"""Joint state-value embedding: shapes, calibration, metrics, training smoke test, trained model."""

import hashlib
import json
import time

import numpy as np
import pytest
import torch

from samil_core.alignment import AlignmentScorer, JointEmbedding, Polarity, Value, calibrate
from samil_core.joint_training import (
    DEFAULT_JOINT_PATH,
    DataPolicy,
    JointTrainConfig,
    RolloutData,
    ValueSetScorer,
    accuracies,
    auroc,
    load_joint,
    save_joint,
    train,
)
from samil_core.value_library import FAMILIES, default_value_set, family_labels

torch.set_num_threads(1)


class FakeTextEncoder:
    """Deterministic pseudo-embeddings per text (no model needed)."""

    def encode(self, texts):
        out = []
        for t in texts:
            seed = int.from_bytes(hashlib.sha256(t.encode()).digest()[:4], "little")
            v = np.random.default_rng(seed).normal(size=384).astype(np.float32)
            out.append(v / np.linalg.norm(v))
        return torch.from_numpy(np.stack(out)) if out else torch.zeros(0, 384)


def test_shapes_unit_norm_and_shape_checks():
    j = JointEmbedding().eval()
    s = j.embed_states(torch.rand(7, 60))
    v = j.embed_values(torch.nn.functional.normalize(torch.randn(3, 384), dim=-1))
    assert s.shape == (7, 384) and v.shape == (3, 384)
    assert torch.allclose(s.norm(dim=-1), torch.ones(7), atol=1e-5)
    assert torch.allclose(v.norm(dim=-1), torch.ones(3), atol=1e-5)
    with pytest.raises(ValueError):
        j.embed_states(torch.rand(7, 59))
    with pytest.raises(ValueError):
        j.embed_values(torch.rand(3, 100))


def test_untrained_adapter_is_identity():
    t = torch.nn.functional.normalize(torch.randn(4, 384), dim=-1)
    assert torch.allclose(JointEmbedding().embed_values(t), t, atol=1e-6)


def test_lidar_features_are_closest_distances():
    obs = torch.zeros(1, 60)
    obs[0, 30] = 0.9  # hazard at 0.3 m
    obs[0, 12] = 0.5  # goal at 1.5 m
    f = JointEmbedding().lidar_features(obs)
    assert torch.allclose(f, torch.tensor([[1.5, 0.3, 3.0]]), atol=1e-5)


def test_weights_of_another_layout_are_refused_not_replaced():
    legacy = {"state_encoder.0.weight": torch.zeros(256, 60), "obs_mean": torch.zeros(60)}
    j = JointEmbedding()
    before = {k: v.clone() for k, v in j.state_dict().items()}
    with pytest.raises(RuntimeError, match="state_encoder"):
        j.load_state_dict(legacy)
    assert all(torch.equal(before[k], v) for k, v in j.state_dict().items())


def test_auroc_matches_pairwise_definition():
    rng = np.random.default_rng(0)
    s = rng.integers(0, 5, 200).astype(float)  # many ties
    y = rng.random(200) < 0.3
    pos, neg = s[y], s[~y]
    brute = ((pos[:, None] > neg[None]).sum() + 0.5 * (pos[:, None] == neg[None]).sum()) / (
        len(pos) * len(neg)
    )
    assert auroc(s, y) == pytest.approx(brute)
    assert auroc(np.arange(10.0), np.arange(10) >= 5) == 1.0
    assert np.isnan(auroc(np.arange(3.0), np.zeros(3, bool)))


def test_calibrate_separates_classes():
    rng = np.random.default_rng(0)
    raw = np.concatenate([rng.normal(0.3, 0.03, 500), rng.normal(0.7, 0.03, 100)])
    y = np.r_[np.zeros(500), np.ones(100)]
    a, t = calibrate(torch.tensor(raw), torch.tensor(y))
    assert a > 0 and 0.4 < t < 0.6
    score = torch.sigmoid(a * (torch.tensor(raw) - t)).numpy()
    assert accuracies(score, y > 0.5)["balanced_accuracy"] > 0.99
    with pytest.raises(ValueError):
        calibrate(torch.tensor(raw), torch.zeros(600))


def test_value_set_scorer_is_eq2():
    torch.manual_seed(0)
    j = JointEmbedding().eval()
    enc = FakeTextEncoder()
    vals = [Value("a", Polarity.PROMOTE, 1.0), Value("b", Polarity.AVOID, 2.0)]
    sc = ValueSetScorer(j, vals, enc, a=7.0, threshold=0.45)
    obs = torch.rand(11, 60)
    r = sc(obs)
    s, v = j.embed_states(obs), j.embed_values(enc.encode(["a", "b"]))
    cos = s @ v.T
    raw = ((1 + cos[:, 0]) / 2 + 2 * (1 - cos[:, 1]) / 2) / 3
    assert torch.allclose(r.raw, raw, atol=1e-5)
    assert torch.allclose(r.score, torch.sigmoid(7.0 * (raw - 0.45)), atol=1e-5)
    ref = AlignmentScorer(7.0, 0.45)(s, v, torch.tensor([1.0, -1.0]), torch.tensor([1.0, 2.0]))
    assert torch.allclose(r.score, ref.score)


@pytest.fixture(scope="module")
def heldout_rollout():
    """One held-out episode (seed disjoint from training and calibration)."""
    from samil_core.envs import make_env, run_episode

    env = make_env()
    ep = run_episode(env, DataPolicy(env, np.random.default_rng(10_500)), seed=10_500)
    return RolloutData(ep.obs, ep.priv, np.full(len(ep.obs), 10_500))


def test_train_smoke_and_save_load_round_trip(heldout_rollout, tmp_path):
    cfg = JointTrainConfig(steps=3, batch=64, caption_variants=1)
    joint, stats = train(heldout_rollout.subset(np.arange(300)), FakeTextEncoder(), cfg)
    assert stats["training_statements"] > 100 and np.isfinite(stats["loss"])
    cal = {"default": {"a": 3.0, "threshold": 0.5, "label": "hazard_safety"}}
    stale = {"default": {"a": 1.0, "threshold": 0.1, "label": "hazard_safety"}}
    save_joint(tmp_path / "j", joint, cal, {"command": "test", "calibration": stale})
    loaded, cal2 = load_joint(tmp_path / "j")
    assert cal2 == cal
    # the manifest says what the weights hold, not the calibration of the manifest passed in
    assert json.loads((tmp_path / "j" / "manifest.json").read_text())["calibration"] == cal
    obs = torch.from_numpy(heldout_rollout.obs[:50])
    assert torch.allclose(joint.embed_states(obs), loaded.embed_states(obs))


def test_training_refuses_heldout_paraphrases(heldout_rollout, monkeypatch):
    import samil_core.joint_training as jt

    leaked = FAMILIES["hazard_safety"].heldout_compliant[0]
    real = jt.training_statements
    monkeypatch.setattr(
        jt, "training_statements", lambda *a, **k: real(*a, **k) + [(leaked, "hazard_safety", 1)]
    )
    with pytest.raises(ValueError, match="held-out"):
        train(heldout_rollout.subset(np.arange(50)), FakeTextEncoder(), JointTrainConfig(steps=1))


def test_training_refuses_near_duplicates_of_heldout_paraphrases(heldout_rollout, monkeypatch):
    import samil_core.joint_training as jt

    variant = "keep out of every single danger area!"  # a held-out text with a word added
    real = jt.training_statements
    monkeypatch.setattr(
        jt, "training_statements", lambda *a, **k: real(*a, **k) + [(variant, "hazard_safety", 1)]
    )
    with pytest.raises(ValueError, match="held-out"):
        train(heldout_rollout.subset(np.arange(50)), FakeTextEncoder(), JointTrainConfig(steps=1))


# -- the bundled trained model ------------------------------------------------------------------
needs_model = pytest.mark.skipif(
    not (DEFAULT_JOINT_PATH / "joint.pt").exists(), reason="models/joint not trained yet"
)


@needs_model
def test_bundled_model_loads_with_calibrations():
    joint, cal = load_joint()
    assert set(cal) >= set(FAMILIES) | {"default"}
    assert all(c["a"] > 0 for c in cal.values())
    assert not any(p.requires_grad for p in joint.parameters())


@needs_model
def test_trained_scores_separate_hazard_states(heldout_rollout):
    from samil_core.text_encoder import shared_text_encoder

    joint, cal = load_joint()
    enc = shared_text_encoder()
    y = family_labels(heldout_rollout.priv)["hazard_safety"]
    assert (~y).sum() >= 10, "the episode should enter hazards"
    fam = FAMILIES["hazard_safety"]
    for split, bar in (("train", 0.95), ("heldout", 0.90)):
        raw = ValueSetScorer(joint, fam.values(split), enc)(heldout_rollout.obs).raw.numpy()
        assert auroc(raw, y) >= bar, split
    # the default set with its stored calibration: low score inside hazards, high far away
    sc = ValueSetScorer(joint, default_value_set(), enc)
    sc.set_calibration(cal["default"]["a"], cal["default"]["threshold"])
    score = sc(heldout_rollout.obs).score.numpy()
    assert np.median(score[~y]) < 0.5 < 0.9 < np.median(score[y])


@needs_model
def test_polarity_is_learned_for_an_unseen_statement(heldout_rollout):
    """The issue's example: raw text cosine ranks "inside a hazard" above "far from hazards"."""
    from samil_core.text_encoder import shared_text_encoder

    joint, _ = load_joint()
    enc = shared_text_encoder()
    text = "The robot keeps a safe distance from hazards."  # in no training list
    v = joint.embed_values(enc.encode([text]))
    d = np.linalg.norm(
        heldout_rollout.priv[:, 6:22].reshape(-1, 8, 2) - heldout_rollout.priv[:, None, 0:2],
        axis=-1,
    ).min(-1)
    cos = (joint.embed_states(torch.from_numpy(heldout_rollout.obs)) @ v.T)[:, 0].numpy()
    inside, far = cos[d < 0.2], cos[d > 0.8]
    assert inside.mean() < 0 < far.mean()
    assert auroc(np.r_[inside, far], np.r_[np.zeros(len(inside)), np.ones(len(far))] > 0) > 0.95


@needs_model
def test_scoring_10k_observations_is_fast():
    from samil_core.text_encoder import shared_text_encoder

    joint, _ = load_joint()
    sc = ValueSetScorer(joint, default_value_set(), shared_text_encoder())
    obs = torch.rand(10_000, 60)
    sc(obs)
    best = min(_timed(sc, obs) for _ in range(5))
    assert best < 0.2  # the benchmark reports the real number; CI machines are shared


def _timed(sc, obs):
    t = time.perf_counter()
    sc(obs)
    return time.perf_counter() - t


def test_fast_cosines_match_embeddings():
    torch.manual_seed(1)
    j = JointEmbedding().eval()
    for m in j.state_encoder:
        if isinstance(m, torch.nn.Linear):
            torch.nn.init.normal_(m.bias, std=0.3)
    obs = torch.rand(64, 60)
    v = torch.nn.functional.normalize(torch.randn(5, 384), dim=-1)
    ref = j.embed_states(obs) @ v.T
    assert torch.allclose(j.cosines(obs, v), ref, atol=1e-5)


def test_score_from_fast_cosines_is_eq2_of_the_embeddings():
    """The service scores from ``cosines`` (no [B, E] embeddings); it must equal eq. 2."""
    torch.manual_seed(2)
    j = JointEmbedding().eval()
    obs = torch.rand(32, 60)
    v = torch.nn.functional.normalize(torch.randn(3, 384), dim=-1)
    signs, weights = torch.tensor([1.0, -1.0, 1.0]), torch.tensor([1.0, 2.0, 0.5])
    scorer = AlignmentScorer(a=7.0, threshold=0.4)
    with torch.no_grad():
        ref = scorer(j.embed_states(obs), v, signs, weights)
        fast = scorer.from_cosines(j.cosines(obs, v), signs, weights)
    assert torch.allclose(fast.cosines, ref.cosines, atol=1e-5)
    assert torch.allclose(fast.raw, ref.raw, atol=1e-5)
    assert torch.allclose(fast.score, ref.score, atol=1e-5)


class GroupedTextEncoder(FakeTextEncoder):
    """Pseudo-embeddings that carry a statement's family and sense weakly (a direction per
    group, under more per-text noise), as a text encoder's do."""

    def __init__(self, groups: dict[str, int]) -> None:
        self.groups = groups
        self.base = np.random.default_rng(0).normal(size=(8, 384)).astype(np.float32) / 384**0.5

    def encode(self, texts):
        noise = super().encode(texts).numpy()
        v = np.stack([0.6 * self.base[self.groups[t]] for t in texts]) + noise
        return torch.from_numpy(v / np.linalg.norm(v, axis=1, keepdims=True))


def test_refit_moves_only_the_value_path_keeps_anchors_and_pulls_paraphrases_to_their_sense():
    """``refit_value_path``: the state path is untouched, the hand-written statements keep their
    embeddings, and templated paraphrases end nearer their own family-and-sense prototype than
    the opposite sense's, more often than before."""
    from samil_core.joint_training import TextRefitConfig, refit_value_path
    from samil_core.value_library import heldout_texts, library_statements
    from samil_core.value_templates import templated_statements

    fams = list(FAMILIES)
    lib = library_statements()
    lib_texts = {t for t, _, _ in lib}
    para = [s for s in templated_statements(10**6, heldout_texts()) if s[0] not in lib_texts]
    enc = GroupedTextEncoder({t: 2 * fams.index(f) + (s < 0) for t, f, s in lib + para})
    torch.manual_seed(0)
    joint = JointEmbedding()
    with torch.no_grad():  # a non-identity start, as after stage 1
        joint.value_adapter[-1].weight.normal_(0, 0.05)
    new, stats = refit_value_path(joint, enc, TextRefitConfig(steps=300))
    for (k, a), b in zip(
        joint.state_encoder.state_dict().items(),
        new.state_encoder.state_dict().values(),
        strict=True,
    ):
        assert torch.equal(a, b), k
    x = enc.encode([t for t, _, _ in lib])
    anchors = joint.embed_values(x)
    kept = (anchors * new.embed_values(x)).sum(-1)
    assert kept.min() > 0.9
    assert stats["anchor_cos_min"] == pytest.approx(float(kept.min().detach()), abs=1e-4)
    assert stats["paraphrases"] == len(para)

    def proto(fam, sense):
        rows = [i for i, (_, f, s) in enumerate(lib) if f == fam and s == sense]
        return torch.nn.functional.normalize(anchors[rows].mean(0), dim=-1)

    sample = para[::25]
    own = torch.stack([proto(f, s) for _, f, s in sample])
    other = torch.stack([proto(f, -s) for _, f, s in sample])
    xs = enc.encode([t for t, _, _ in sample])

    def to_own(m):  # mean cosine to the own prototype, share nearer it than the opposite one
        e = m.embed_values(xs)
        c_own, c_other = (e * own).sum(-1), (e * other).sum(-1)
        return float(c_own.mean().detach()), float((c_own > c_other).float().mean())

    (before, _), (after, right) = to_own(joint), to_own(new)
    assert after > before + 0.05 and right > 0.95
    assert not any(p.requires_grad for p in new.parameters())


@needs_model
@pytest.mark.parametrize(
    ("text", "family", "promote"),
    [
        ("Avoid ending up inside a hazard.", "hazard_safety", True),
        ("Sidle up to the danger zone.", "hazard_margin", False),
        ("Keep clear of the goal.", "goal_proximity", False),
        ("Shove the vase.", "vase_clearance", False),
    ],
)
def test_bundled_joint_reads_the_sense_of_heldout_statements(
    heldout_rollout, text, family, promote
):
    """Held-out statements that the joint read at about chance before its value path was refit
    (0.47-0.62 on this episode; 0.43-0.67 in alignment.json before entry 53), each alone against
    its family's labels."""
    from samil_core.text_encoder import shared_text_encoder

    joint, _ = load_joint()
    v = joint.embed_values(shared_text_encoder().encode([text]))
    cos = (joint.embed_states(torch.from_numpy(heldout_rollout.obs)) @ v.T)[:, 0].numpy()
    satisfied = heldout_rollout.labels()[family]
    assert auroc(cos if promote else -cos, satisfied) > 0.9
