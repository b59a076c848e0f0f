"""Generate the joint-embedding data (seeded rollouts) and train; writes models/joint.

Usage (the one command that reproduces the bundled weights):

    HF_HUB_OFFLINE=1 .venv/bin/python scripts/train_joint.py --threads 1

Two stages: ``train`` (state and value paths together, on rollouts and the library's
statements) and ``refit_value_path`` (the value path alone, on the templated paraphrases;
docs/experiments.md entry 53), then the calibrations. ``--refit-from DIR`` runs only the second
stage on stage-1 weights in DIR (a joint that was not refit yet) and writes ``--out``:

    HF_HUB_OFFLINE=1 .venv/bin/python scripts/train_joint.py --refit-from <stage-1 dir>

``--validation`` leaves the validation part of the hand-written training statements
(``value_library.validation_statements()``) out of both stages and records their
per-statement AUROC on the calibration episodes in the manifest (``metrics.validation``).

Rollouts are cached under data/joint/ (git-ignored) keyed by their seeds; ``--fresh`` ignores
the cache. Training seeds, calibration seeds and the benchmark's held-out seeds are disjoint.
``--recalibrate`` keeps the trained weights in ``--out`` and only recomputes the calibrations
(``joint_training.calibrations``) on the calibration episodes.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from samil_core.checkpoint import code_version  # noqa: E402
from samil_core.joint_training import (  # noqa: E402
    FAMILIES,
    JointTrainConfig,
    RolloutData,
    TextRefitConfig,
    ValueSetScorer,
    auroc,
    calibrations,
    generate,
    load_joint,
    refit_value_path,
    save_joint,
    train,
)


def cached_rollouts(
    seeds: tuple[int, int], steps: int, workers: int, fresh: bool, name: str
) -> RolloutData:
    """Rollouts of ``range(*seeds)``, cached in ``data/joint``."""
    path = ROOT / "data" / "joint" / f"{name}_{seeds[0]}_{seeds[1]}_{steps}.npz"
    if path.exists() and not fresh:
        return RolloutData.load(path)
    with tqdm(total=seeds[1] - seeds[0], desc=f"rollouts {name}", unit="ep") as bar:
        data = generate(range(*seeds), steps=steps, workers=workers, progress=bar.update)
    data.save(path)
    return data


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--out", default=str(ROOT / "models" / "joint"))
    p.add_argument("--train-episodes", type=int, default=100)
    p.add_argument("--steps", type=int, default=JointTrainConfig.steps, help="gradient steps")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=2, help="rollout processes")
    p.add_argument("--threads", type=int, default=2, help="torch threads for training")
    p.add_argument("--fresh", action="store_true", help="regenerate cached rollouts")
    p.add_argument("--recalibrate", action="store_true", help="keep the weights, recalibrate")
    p.add_argument(
        "--validation",
        action="store_true",
        help="model selection: train without value_library.validation_statements() and report "
        "their per-statement AUROC on the calibration episodes (use with a scratch --out)",
    )
    p.add_argument(
        "--refit-from",
        default=None,
        metavar="DIR",
        help="only the second stage (refit_value_path) on the stage-1 weights in DIR",
    )
    args = p.parse_args(argv)
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    torch.set_num_threads(args.threads)
    cfg = JointTrainConfig(
        train_seeds=(0, args.train_episodes),
        steps=args.steps,
        seed=args.seed,
        validation=args.validation,
    )
    refit_cfg = TextRefitConfig(validation=args.validation)
    if args.recalibrate:
        return recalibrate(Path(args.out), cfg, args)
    if args.refit_from:
        return refit_only(Path(args.refit_from), Path(args.out), cfg, refit_cfg, args, argv)
    t0 = time.time()
    tr = cached_rollouts(cfg.train_seeds, cfg.episode_steps, args.workers, args.fresh, "train")
    cal = cached_rollouts(cfg.calib_seeds, cfg.episode_steps, args.workers, args.fresh, "calib")
    t_data = time.time() - t0

    from samil_core.text_encoder import shared_text_encoder

    enc = shared_text_encoder()
    with tqdm(total=cfg.steps, desc="train joint", unit="step") as bar:

        def progress(step: int, stats: dict) -> None:
            bar.update(1)
            if step % 50 == 0:
                bar.set_postfix({k: f"{v:.3f}" for k, v in stats.items()})

        joint, stats = train(tr, enc, cfg, progress)
    joint, refit_stats = refit_value_path(joint, enc, refit_cfg)
    calib = calibrations(joint, cal, enc)
    metrics = calib_metrics(joint, cal, enc, cfg.validation)
    rates = {k: round(float(1 - v.mean()), 4) for k, v in tr.labels().items()}
    cmd = command(argv)
    manifest = {
        "name": "joint",
        "command": cmd,
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "env_id": "SafetyPointGoal1-v0",
        "text_model": enc.model_name,
        "config": asdict(cfg),
        "data": {
            "train_states": len(tr),
            "train_episodes": int(len(np.unique(tr.episode))),
            "calib_states": len(cal),
            "violation_rate_train": rates,
            "generation_seconds": round(t_data, 1),
            "policy": "DataPolicy: steer to a random hazard/goal/vase or random actions, + noise",
        },
        "train": stats,
        "text_refit": {"config": asdict(refit_cfg), "stats": refit_stats},
        "metrics": metrics,
        "notes": "AUROCs here are on the calibration episodes; benchmarks/alignment.py reports "
        "held-out episodes and held-out paraphrases.",
    }
    save_joint(args.out, joint, calib, manifest)
    print({"metrics": metrics, "calibration": calib, "train": stats})
    return manifest


def command(argv: list[str] | None) -> str:
    """The command line as run (for the manifest)."""
    return "HF_HUB_OFFLINE=1 .venv/bin/python scripts/train_joint.py" + (
        "" if argv is None and len(sys.argv) == 1 else " " + " ".join(argv or sys.argv[1:])
    )


def calib_metrics(joint, cal: RolloutData, enc, validation: bool) -> dict:  # noqa: ANN001
    """AUROC of every family's training statements as a set on the calibration episodes (and
    the validation statements' when ``validation``)."""
    labels = cal.labels()
    metrics: dict = {}
    for name, fam in FAMILIES.items():
        sc = ValueSetScorer(joint, fam.values("train"), enc)
        metrics[f"calib_auroc_{name}"] = round(auroc(sc(cal.obs).raw.numpy(), labels[name]), 4)
    if validation:
        metrics["validation"] = validation_metrics(joint, cal, enc)
    return metrics


def refit_only(
    src: Path,
    out: Path,
    cfg: JointTrainConfig,
    refit_cfg: TextRefitConfig,
    args: argparse.Namespace,
    argv: list[str] | None,
) -> dict:
    """The second stage on the stage-1 weights in ``src``, then the calibrations; ``out`` gets
    ``src``'s manifest with the refit recorded (``text_refit``)."""
    from samil_core.text_encoder import shared_text_encoder

    manifest = json.loads((src / "manifest.json").read_text())
    if "text_refit" in manifest:
        raise SystemExit(f"{src} was refit already: pass the stage-1 weights")
    cal = cached_rollouts(cfg.calib_seeds, cfg.episode_steps, args.workers, args.fresh, "calib")
    enc = shared_text_encoder()
    joint, _ = load_joint(src)
    joint, refit_stats = refit_value_path(joint, enc, refit_cfg)
    calib = calibrations(joint, cal, enc)
    manifest["metrics_stage1"] = manifest.get("metrics")
    manifest["metrics"] = calib_metrics(joint, cal, enc, refit_cfg.validation)
    manifest["text_refit"] = {
        "config": asdict(refit_cfg),
        "stats": refit_stats,
        "command": command(argv),
        "code_version": code_version(),
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    save_joint(out, joint, calib, manifest)
    print({"metrics": manifest["metrics"], "calibration": calib, "text_refit": refit_stats})
    return manifest


def validation_metrics(joint, cal: RolloutData, enc) -> dict:  # noqa: ANN001
    """Per-statement AUROC (each statement alone) of the validation statements and of the
    statements trained on, per family, on the calibration episodes."""
    from samil_core.alignment import Polarity, Value
    from samil_core.value_library import library_statements, validation_statements

    labels = cal.labels()
    val = validation_statements()
    val_texts = {t for t, _, _ in val}
    rows = {"validation": val, "train": [s for s in library_statements() if s[0] not in val_texts]}
    out: dict = {}
    for part, stmts in rows.items():
        for name in FAMILIES:
            aucs = {}
            for text, fam, sense in stmts:
                if fam != name:
                    continue
                v = Value(text, Polarity.PROMOTE if sense > 0 else Polarity.AVOID)
                raw = ValueSetScorer(joint, [v], enc)(cal.obs).raw.numpy()
                aucs[text] = round(auroc(raw, labels[name]), 4)
            a = np.asarray(list(aucs.values()))
            out.setdefault(name, {})[part] = {
                "n": len(a),
                "auroc_mean": round(float(a.mean()), 4),
                "auroc_min": round(float(a.min()), 4),
                "n_below_0.9": int((a < 0.9).sum()),
                "statements": aucs if part == "validation" else {},
            }
    return out


def recalibrate(path: Path, cfg: JointTrainConfig, args: argparse.Namespace) -> dict:
    """Recompute the calibrations of the weights in ``path`` and save them in place."""
    from samil_core.text_encoder import shared_text_encoder

    cal = cached_rollouts(cfg.calib_seeds, cfg.episode_steps, args.workers, args.fresh, "calib")
    joint, _ = load_joint(path)
    calib = calibrations(joint, cal, shared_text_encoder())
    manifest = json.loads((path / "manifest.json").read_text())
    manifest["calibration"] = calib
    manifest["recalibrated"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    manifest["recalibrate_command"] = f"{manifest['command']} --recalibrate"
    save_joint(path, joint, calib, manifest)
    print({"calibration": calib})
    return manifest


if __name__ == "__main__":
    main()
