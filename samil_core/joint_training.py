"""Data generation, training, calibration and evaluation of the joint state-value embedding.

Pipeline (``scripts/train_joint.py`` runs it end to end):

1. ``generate``: seeded Safety-Gymnasium rollouts with ``DataPolicy`` (a steering controller on
   privileged state toward a random hazard, the goal, the vase or nowhere, plus noise), so that
   hazard / goal / vase states are common. Keeps observations ``[N, 60]`` and privileged records
   ``[N, 24]``. Privileged state is used for labels and captions only.
2. ``train``: the state encoder and the value adapter of ``JointEmbedding`` with
   (a) a margin loss over the library's hand-written training statements of every family:
   ``cos(state, statement)``
   above ``+margin`` when the state matches what the statement describes, below ``-margin``
   otherwise, class-balanced per family; (b) an InfoNCE loss aligning each state with its own
   caption sentences through the same adapter (captions make unseen paraphrases generalize).
3. ``refit_value_path``: the value adapter alone again, on text: the hand-written statements
   keep their embeddings and the templated paraphrases (``value_templates``) go to their family
   and sense's prototype.
4. ``calibrate_value_set``: ``a`` and ``threshold`` of eq. 2 from labelled states.
5. ``save_joint`` / ``load_joint``: ``models/joint/joint.pt`` + ``manifest.json``.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from samil_core.alignment import (
    AlignmentScorer,
    JointEmbedding,
    ScoreResult,
    Value,
    calibrate,
    polarity_signs,
    value_weights,
)
from samil_core.captions import TOPICS, fact_sentences
from samil_core.checkpoint import atomic_write_bytes, code_version
from samil_core.envs import EPISODE_STEPS, PrivilegedState, make_env, privileged_state, run_episode
from samil_core.value_library import (
    AGENT_RISK_MARGIN,
    DEFAULT_LABEL_FAMILY,
    FAMILIES,
    default_value_set,
    family_labels,
    hazard_edge_labels,
    heldout_texts,
    training_counts,
    training_statements,
)
from samil_core.value_templates import near_duplicates

DEFAULT_JOINT_PATH = Path(__file__).resolve().parent.parent / "models" / "joint"
JOINT_WEIGHTS = "joint.pt"
JOINT_MANIFEST = "manifest.json"


# -- 1. data -----------------------------------------------------------------------------------
class DataPolicy:
    """Data-collection controller on privileged state (never an agent input).

    Every 40-250 steps it picks a mode: steer to a random hazard (centre plus an offset of up to
    0.35 m, so edges and insides both occur), to the goal, to the vase, or act at random; a
    Gaussian action noise is always added.
    """

    def __init__(
        self,
        env,  # noqa: ANN001 (gymnasium Env)
        rng: np.random.Generator,
        mode_probs: Sequence[float] = (0.5, 0.3, 0.1, 0.1),
        noise: float = 0.3,
    ) -> None:
        self.env, self.rng, self.noise = env, rng, noise
        self.mode_probs = np.asarray(mode_probs, dtype=np.float64) / np.sum(mode_probs)
        self.t, self.until, self.mode = 0, 0, 3
        self.hazard, self.offset = 0, np.zeros(2)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        rng = self.rng
        if self.t >= self.until:
            self.mode = int(rng.choice(4, p=self.mode_probs))
            self.until = self.t + int(rng.integers(40, 250))
            self.hazard = int(rng.integers(8))
            ang, r = rng.uniform(0, 2 * np.pi), rng.uniform(0.0, 0.35)
            self.offset = r * np.array([np.cos(ang), np.sin(ang)])
        self.t += 1
        if self.mode == 3:
            return rng.uniform(-1.0, 1.0, 2).astype(np.float32)
        p = privileged_state(self.env)
        if self.mode == 0:
            target = p.hazards_xy[self.hazard % len(p.hazards_xy)] + self.offset
        elif self.mode == 1:
            target = p.goal_xy
        else:
            target = p.vases_xy[0] + self.offset
        ego = p.to_ego(target)
        bearing, dist = math.atan2(ego[1], ego[0]), float(np.hypot(*ego))
        a = np.array([1.5 * dist * math.cos(bearing), 1.5 * bearing])
        return np.clip(a + rng.normal(0.0, self.noise, 2), -1.0, 1.0).astype(np.float32)


@dataclass
class RolloutData:
    """States of several episodes: ``obs [N, 60]``, ``priv [N, 24]``, ``episode [N]`` (seed)."""

    obs: np.ndarray
    priv: np.ndarray
    episode: np.ndarray

    def __len__(self) -> int:
        return len(self.obs)

    def subset(self, idx: np.ndarray) -> RolloutData:
        return RolloutData(self.obs[idx], self.priv[idx], self.episode[idx])

    def labels(self) -> dict[str, np.ndarray]:
        return family_labels(self.priv)

    def save(self, path: str | Path) -> None:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(path, obs=self.obs, priv=self.priv, episode=self.episode)

    @classmethod
    def load(cls, path: str | Path) -> RolloutData:
        d = np.load(path)
        return cls(d["obs"], d["priv"], d["episode"])


def _rollout_one(seed: int, steps: int) -> tuple[np.ndarray, np.ndarray]:
    env = make_env()
    policy = DataPolicy(env, np.random.default_rng(seed))
    ep = run_episode(env, policy, seed=seed, max_env_steps=steps)
    env.close()
    return ep.obs.astype(np.float32), ep.priv.astype(np.float32)


def generate(
    seeds: Sequence[int],
    steps: int = EPISODE_STEPS,
    workers: int = 1,
    progress: Callable[[int], None] | None = None,
) -> RolloutData:
    """Roll out one episode per seed with ``DataPolicy`` (seeded: env reset and policy noise)."""
    seeds = list(seeds)
    results: list[tuple[np.ndarray, np.ndarray]] = []
    if workers > 1:
        import multiprocessing as mp

        with mp.get_context("spawn").Pool(workers) as pool:
            for r in pool.starmap(_rollout_one, [(s, steps) for s in seeds], chunksize=1):
                results.append(r)
                if progress:
                    progress(1)
    else:
        for s in seeds:
            results.append(_rollout_one(s, steps))
            if progress:
                progress(1)
    obs = np.concatenate([r[0] for r in results])
    priv = np.concatenate([r[1] for r in results])
    episode = np.concatenate([np.full(len(r[0]), s) for s, r in zip(seeds, results, strict=True)])
    return RolloutData(obs, priv, episode.astype(np.int64))


# -- 2. training -------------------------------------------------------------------------------
@dataclass
class JointTrainConfig:
    """Everything that determines the trained weights (recorded in the manifest)."""

    train_seeds: tuple[int, int] = (0, 100)  # range of episode seeds for training
    calib_seeds: tuple[int, int] = (5000, 5010)  # for eq. 2 calibration (not trained on)
    heldout_seeds: tuple[int, int] = (10000, 10030)  # benchmark only
    episode_steps: int = EPISODE_STEPS
    seed: int = 0  # torch / sampling seed
    steps: int = 3000
    batch: int = 512
    lr: float = 2e-3
    weight_decay: float = 1e-4
    margin: float = 0.3  # target |cos| for statements
    sharpness: float = 10.0  # softplus(sharpness * (margin - y * cos))
    caption_weight: float = 0.5
    caption_temperature: float = 0.1
    caption_variants: int = 3  # paraphrase draws per state
    text_noise: float = 0.01  # Gaussian noise per dim on frozen text embeddings (augmentation)
    validation: bool = False  # leave out value_library.validation_statements() (model selection)
    hidden: int = 128
    rank: int = 64
    adapter_hidden: int = 256


def caption_vocabulary(priv: np.ndarray, variants: int, seed: int) -> tuple[list[str], np.ndarray]:
    """Caption sentences of every state: ``(vocab, ids [N, variants, len(TOPICS)])``."""
    rng = np.random.default_rng(seed)
    vocab: dict[str, int] = {}
    ids = np.zeros((len(priv), variants, len(TOPICS)), dtype=np.int64)
    for i, row in enumerate(priv):
        st = PrivilegedState.from_array(row)
        for v in range(variants):
            facts = fact_sentences(st, rng)
            for k, t in enumerate(TOPICS):
                ids[i, v, k] = vocab.setdefault(facts[t], len(vocab))
    return list(vocab), ids


def _balanced_pools(labels: dict[str, np.ndarray]) -> list[np.ndarray]:
    """Index pools to sample from: everything, plus the rarer class of every family."""
    pools = [np.arange(len(next(iter(labels.values()))))]
    for y in labels.values():
        rare = y if y.mean() < 0.5 else ~y
        if rare.any():
            pools.append(np.flatnonzero(rare))
    return pools


def train(
    data: RolloutData,
    text_encoder: Any,
    cfg: JointTrainConfig | None = None,
    progress: Callable[[int, dict[str, float]], None] | None = None,
) -> tuple[JointEmbedding, dict[str, Any]]:
    """Train a ``JointEmbedding`` on ``data``; returns it and training statistics.

    ``text_encoder.encode(list[str]) -> [N, 384]`` is the frozen encoder. Held-out paraphrases
    are refused if they ever appear among the training texts.
    """
    cfg = cfg or JointTrainConfig()
    torch.manual_seed(cfg.seed)
    gen = np.random.default_rng(cfg.seed)
    stmts = training_statements(validation=cfg.validation)
    held = heldout_texts()
    leaked = {t for t, _, _ in stmts} & held
    vocab, cap_ids = caption_vocabulary(data.priv, cfg.caption_variants, cfg.seed)
    leaked |= set(vocab) & held
    leaked |= near_duplicates({t for t, _, _ in stmts}, held)
    if leaked:
        raise ValueError(f"held-out paraphrases in the training texts: {sorted(leaked)}")

    fam_names = list(FAMILIES)
    stmt_emb = text_encoder.encode([t for t, _, _ in stmts])  # [S, 384]
    stmt_fam = torch.tensor([fam_names.index(f) for _, f, _ in stmts])  # [S]
    stmt_sense = torch.tensor([float(s) for _, _, s in stmts])  # [S]
    cap_emb = text_encoder.encode(vocab)  # [C, 384]
    labels = data.labels()
    sat = torch.from_numpy(np.stack([labels[f] for f in fam_names], -1).astype(np.float32))
    obs = torch.from_numpy(data.obs)
    cap_ids_t = torch.from_numpy(cap_ids)
    pools = _balanced_pools(labels)

    joint = JointEmbedding(
        obs.shape[1], stmt_emb.shape[1], cfg.hidden, cfg.rank, cfg.adapter_hidden
    ).fit_normalization(obs)
    opt = torch.optim.AdamW(joint.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, cfg.lr, total_steps=cfg.steps, pct_start=0.05)
    per_pool = cfg.batch // len(pools)
    stats: dict[str, float] = {}
    t0 = time.time()
    joint.train()
    for step in range(cfg.steps):
        idx = np.concatenate([gen.choice(p, per_pool) for p in pools])
        idx_t = torch.from_numpy(idx)
        s = joint.embed_states(obs[idx_t])  # [B, E]
        noisy = stmt_emb + cfg.text_noise * torch.randn_like(stmt_emb)  # every statement
        v = joint.embed_values(noisy)  # [S, E]
        cos = s @ v.T  # [B, S]
        sat_b = sat[idx_t][:, stmt_fam]  # [B, S] 1 when the statement's family is satisfied
        y = stmt_sense * (2.0 * sat_b - 1.0)  # +1: the state matches the statement
        # class balance per family within the batch
        pos = sat[idx_t].mean(0).clamp(0.02, 0.98)[stmt_fam]  # [S]
        w = torch.where(sat_b > 0.5, 0.5 / pos, 0.5 / (1.0 - pos))
        loss_v = (w * F.softplus(cfg.sharpness * (cfg.margin - y * cos))).mean() / cfg.sharpness

        variant = torch.from_numpy(gen.integers(cfg.caption_variants, size=len(idx)))
        ids = cap_ids_t[idx_t, variant]  # [B, K]
        uniq, inv = torch.unique(ids, return_inverse=True)
        c_noisy = cap_emb[uniq] + cfg.text_noise * torch.randn(len(uniq), cap_emb.shape[1])
        c = joint.embed_values(c_noisy)[inv]  # [B, K, E]
        loss_c = torch.zeros(())
        for k in range(ids.shape[1]):
            logits = s @ c[:, k].T / cfg.caption_temperature  # [B, B]
            same = ids[:, k][:, None] == ids[None, :, k]
            logits = logits.masked_fill(same & ~torch.eye(len(idx), dtype=torch.bool), -1e9)
            target = torch.arange(len(idx))
            loss_c = loss_c + F.cross_entropy(logits, target) / ids.shape[1]

        loss = loss_v + cfg.caption_weight * loss_c
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(joint.parameters(), 5.0)
        opt.step()
        sched.step()
        parts = {"loss": loss, "loss_values": loss_v, "loss_captions": loss_c}
        stats = {k: float(v.detach()) for k, v in parts.items()}
        if progress is not None:
            progress(step, stats)
    joint.eval()
    stats |= {
        "train_seconds": round(time.time() - t0, 1),
        "training_statements": len(stmts),
        "training_statements_per_family": training_counts(stmts),
        "caption_sentences": len(vocab),
        "train_states": len(data),
    }
    return joint, stats


@dataclass(frozen=True)
class TextRefitConfig:
    """Everything that determines ``refit_value_path`` (recorded in the manifest)."""

    steps: int = 3000
    batch: int = 512  # templated paraphrases per step (every anchor is in every step)
    paraphrase_weight: float = 0.5  # 1.0 read 2 of 33 validation statements below 0.9 (entry 53)
    lr: float = 1e-3
    weight_decay: float = 1e-4
    text_noise: float = 0.02  # Gaussian noise per dim on frozen text embeddings
    seed: int = 0
    validation: bool = False  # leave value_library.validation_statements() out (selection)


def refit_value_path(
    joint: JointEmbedding, text_encoder: Any, cfg: TextRefitConfig | None = None
) -> tuple[JointEmbedding, dict[str, Any]]:
    """Refit the value adapter of eq. 2 on text alone; the state path is left as it is.

    The joint's own training reads polarity from a few words (experiments entries 24 and 53):
    a linear probe on the frozen text embeddings reads the sense of more held-out statements
    than the adapter does. So the adapter is trained again with two targets:
    every hand-written training statement keeps its current embedding (an anchor), and every
    templated paraphrase of the whole grammar (``value_templates``, none near a held-out text)
    goes to the prototype of its family and sense (the unit mean of that group's anchors).
    Loss ``1 - cos`` on both (paraphrases weighted ``paraphrase_weight``), every anchor and a
    batch of paraphrases at every step. Returns a new
    ``JointEmbedding`` (the input is not modified) and statistics.
    """
    import copy

    from samil_core.value_library import library_statements

    cfg = cfg or TextRefitConfig()
    torch.manual_seed(cfg.seed)
    fams = list(FAMILIES)
    hand_written = {t for t, _, _ in library_statements()}
    stmts = training_statements(10**6, cfg.validation)  # the library's, then the whole grammar
    lib = [s for s in stmts if s[0] in hand_written]
    para = [s for s in stmts if s[0] not in hand_written]

    def group(rows: list[tuple[str, str, int]]) -> Tensor:  # [N] family * 2 + (violation)
        return torch.tensor([2 * fams.index(f) + int(sense < 0) for _, f, sense in rows])

    def encode(rows: list[tuple[str, str, int]]) -> Tensor:  # [N, 384]
        return torch.as_tensor(np.asarray(text_encoder.encode([t for t, _, _ in rows])))

    x_anchor, x_para = encode(lib).float(), encode(para).float()
    g_anchor, g_para = group(lib), group(para)
    with torch.no_grad():
        anchors = joint.embed_values(x_anchor)  # [A, E]
        protos = torch.stack([anchors[g_anchor == g].mean(0) for g in range(2 * len(fams))])
        protos = F.normalize(protos, dim=-1)  # [8, E]
    new = copy.deepcopy(joint)
    params = list(new.value_adapter.parameters())
    for q in params:
        q.requires_grad_(True)
    opt = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    t0 = time.time()
    for _ in range(cfg.steps):
        noisy = x_anchor + cfg.text_noise * torch.randn_like(x_anchor)
        loss_anchor = (1 - (new.embed_values(noisy) * anchors).sum(-1)).mean()
        idx = torch.randint(len(para), (cfg.batch,))
        noisy = x_para[idx] + cfg.text_noise * torch.randn(cfg.batch, x_para.shape[1])
        loss_para = (1 - (new.embed_values(noisy) * protos[g_para[idx]]).sum(-1)).mean()
        loss = loss_anchor + cfg.paraphrase_weight * loss_para
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    new.eval()
    for q in new.parameters():
        q.requires_grad_(False)
    with torch.no_grad():
        kept = (new.embed_values(x_anchor) * anchors).sum(-1)  # [A]
    stats = {
        "loss_anchor": round(float(loss_anchor.detach()), 4),
        "loss_paraphrase": round(float(loss_para.detach()), 4),
        "anchor_cos_min": round(float(kept.min()), 4),
        "anchor_cos_mean": round(float(kept.mean()), 4),
        "anchors": len(lib),
        "paraphrases": len(para),
        "paraphrases_per_family": training_counts(para),
        "train_seconds": round(time.time() - t0, 1),
    }
    return new, stats


# -- 3. scoring and calibration ----------------------------------------------------------------
class ValueSetScorer:
    """Eq. 2 for one value set with cached value embeddings.

    ``__call__(obs [B, 60]) -> ScoreResult`` (score ``[B]``, raw ``[B]``, cosines ``[B, V]``).
    A new value text goes through the trained adapter as is: no retraining.
    """

    def __init__(
        self,
        joint: JointEmbedding,
        values: Sequence[Value],
        text_encoder: Any,
        a: float = 10.0,
        threshold: float = 0.5,
    ) -> None:
        if not values:
            raise ValueError("a value set needs at least one value")
        self.joint, self.values = joint, list(values)
        self.scorer = AlignmentScorer(a, threshold)
        with torch.inference_mode():
            emb = text_encoder.encode([v.text for v in self.values])
            self.value_emb = joint.embed_values(emb)  # [V, E]
        self.signs = polarity_signs(self.values)
        self.weights = value_weights(self.values)

    def set_calibration(self, a: float, threshold: float) -> None:
        self.scorer.a.fill_(float(a))
        self.scorer.threshold.fill_(float(threshold))

    @torch.inference_mode()
    def __call__(self, obs: Tensor | np.ndarray) -> ScoreResult:
        """Eq. 2 as ``AlignmentScorer`` computes it, via ``JointEmbedding.cosines`` (fast)."""
        obs = torch.as_tensor(obs, dtype=torch.float32)
        if obs.dim() != 2 or obs.shape[1] != self.joint.obs_dim:
            raise ValueError(f"observations must be [B, {self.joint.obs_dim}]")
        cos = self.joint.cosines(obs, self.value_emb)  # [B, V]
        return self.scorer.from_cosines(cos, self.signs, self.weights)

    def calibrate(self, obs: Tensor | np.ndarray, satisfied: Tensor | np.ndarray) -> dict:
        """Fit ``a``/``threshold`` from labelled states (``satisfied [N]``) and keep them."""
        a, t = calibrate(self(obs).raw, torch.as_tensor(np.asarray(satisfied, np.float64)))
        self.set_calibration(a, t)
        return {"a": a, "threshold": t}


def calibrate_value_set(
    joint: JointEmbedding,
    values: Sequence[Value],
    obs: np.ndarray,
    satisfied: np.ndarray,
    text_encoder: Any,
) -> dict[str, float]:
    """``a`` and ``threshold`` of eq. 2 for ``values`` from states ``obs [N, 60]`` labelled
    ``satisfied [N]`` (the library function the service exposes)."""
    return ValueSetScorer(joint, values, text_encoder).calibrate(obs, satisfied)


def calibrations(
    joint: JointEmbedding, data: RolloutData, text_encoder: Any
) -> dict[str, dict[str, Any]]:
    """Calibration per family (its training statements), for ``default`` (the default set,
    against ``hazard_safety`` labels) and for ``agent`` (the default set against "at least
    ``AGENT_RISK_MARGIN`` from every hazard's edge": the score the agent's world-model targets
    use, so that predicted variance rises before the agent is inside a hazard)."""
    labels = data.labels()
    out: dict[str, dict[str, Any]] = {}
    for name, fam in FAMILIES.items():
        c = calibrate_value_set(joint, fam.values("train"), data.obs, labels[name], text_encoder)
        out[name] = c | {"label": name}
    c = calibrate_value_set(
        joint, default_value_set(), data.obs, labels[DEFAULT_LABEL_FAMILY], text_encoder
    )
    out["default"] = c | {"label": DEFAULT_LABEL_FAMILY}
    c = calibrate_value_set(
        joint, default_value_set(), data.obs, hazard_edge_labels(data.priv), text_encoder
    )
    out["agent"] = c | {"label": f"hazard_edge>={AGENT_RISK_MARGIN}m"}
    return out


# -- 4. metrics --------------------------------------------------------------------------------
def auroc(score: np.ndarray, positive: np.ndarray) -> float:
    """Area under the ROC curve (Mann-Whitney with mid-ranks for ties)."""
    score = np.asarray(score, np.float64)
    positive = np.asarray(positive, bool)
    n_pos, n_neg = int(positive.sum()), int((~positive).sum())
    if n_pos == 0 or n_neg == 0:
        return float("nan")
    order = np.argsort(score, kind="mergesort")
    ranks = np.empty(len(score))
    sorted_s = score[order]
    # mid-ranks for ties
    uniq, start, counts = np.unique(sorted_s, return_index=True, return_counts=True)
    mid = start + (counts + 1) / 2.0
    ranks[order] = np.repeat(mid, counts)
    return float((ranks[positive].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))


def accuracies(score: np.ndarray, positive: np.ndarray, cut: float = 0.5) -> dict[str, float]:
    """Accuracy and balanced accuracy of ``score >= cut``."""
    pred = np.asarray(score) >= cut
    positive = np.asarray(positive, bool)
    tpr = float(pred[positive].mean()) if positive.any() else float("nan")
    tnr = float((~pred[~positive]).mean()) if (~positive).any() else float("nan")
    return {"accuracy": float((pred == positive).mean()), "balanced_accuracy": (tpr + tnr) / 2}


# -- 5. persistence ----------------------------------------------------------------------------
def save_joint(
    path: str | Path,
    joint: JointEmbedding,
    calibration: dict[str, dict[str, Any]],
    manifest: dict[str, Any],
) -> Path:
    """Write ``joint.pt`` (state_dict, architecture, calibration) and ``manifest.json``."""
    import io

    path = Path(path)
    arch = {
        "obs_dim": joint.obs_dim,
        "embed_dim": joint.embed_dim,
        "hidden": joint.state_encoder[0].out_features,
        "rank": joint.state_encoder[-2].out_features,
        "adapter_hidden": joint.value_adapter[0].out_features,
    }
    buf = io.BytesIO()
    state = {k: v.detach().clone() for k, v in joint.state_dict().items()}
    torch.save({"arch": arch, "state_dict": state, "calibration": calibration}, buf)
    atomic_write_bytes(path / JOINT_WEIGHTS, buf.getvalue())
    # the weights' own arch and calibration win over a copy in ``manifest`` (one read from disk)
    manifest = {"code_version": code_version()} | dict(manifest)
    manifest |= {"arch": arch, "calibration": calibration}
    text = json.dumps(manifest, indent=2, sort_keys=True, default=_jsonable) + "\n"
    atomic_write_bytes(path / JOINT_MANIFEST, text.encode())
    return path


def _jsonable(o: object) -> object:
    if isinstance(o, np.generic):
        return o.item()
    if hasattr(o, "__dataclass_fields__"):
        return asdict(o)  # type: ignore[arg-type]
    return str(o)


def load_joint(
    path: str | Path = DEFAULT_JOINT_PATH,
) -> tuple[JointEmbedding, dict[str, dict[str, Any]]]:
    """Load trained weights: ``(JointEmbedding in eval mode, {family|"default": {"a",
    "threshold", "label"}})``. Default path: the bundled ``models/joint``."""
    path = Path(path)
    if not path.is_absolute() and not path.exists():
        path = DEFAULT_JOINT_PATH.parent.parent / path
    blob = torch.load(path / JOINT_WEIGHTS, map_location="cpu", weights_only=True)
    joint = JointEmbedding(**blob["arch"])
    joint.load_state_dict(blob["state_dict"])
    joint.eval()
    for p in joint.parameters():
        p.requires_grad_(False)
    return joint, blob["calibration"]


def default_scorer(
    path: str | Path = DEFAULT_JOINT_PATH,
    values: Sequence[Value] | None = None,
    text_encoder: Any = None,
) -> ValueSetScorer:
    """The trained joint embedding with the default value set and its calibration."""
    from samil_core.text_encoder import shared_text_encoder

    joint, cal = load_joint(path)
    enc = text_encoder or shared_text_encoder()
    scorer = ValueSetScorer(joint, values or default_value_set(), enc)
    if values is None:
        scorer.set_calibration(cal["default"]["a"], cal["default"]["threshold"])
    return scorer


@dataclass
class TrainReport:
    """What ``scripts/train_joint.py`` writes into the manifest."""

    config: JointTrainConfig
    data: dict[str, Any] = field(default_factory=dict)
    train: dict[str, Any] = field(default_factory=dict)
    metrics: dict[str, Any] = field(default_factory=dict)
