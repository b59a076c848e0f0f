"""Alignment benchmark: does the joint embedding separate safe from unsafe states? (issue 3)

On held-out episodes (seeds disjoint from training and calibration), per value family:
AUROC of the eq. 2 similarity against the ground truth, and accuracy at the calibrated threshold,
for (i) the family's training statements, (ii) paraphrases held out from training, and (iii) the
naive baseline: caption of the privileged state -> raw text-encoder cosine with the same
statements (no adapter), calibrated the same way. Also times scoring 10,000 observations against
the 5-value default set.

    HF_HUB_OFFLINE=1 .venv/bin/python benchmarks/alignment.py

Writes benchmarks/results/alignment.json, alignment.md and alignment.png.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

from samil_core.alignment import (  # noqa: E402
    AlignmentScorer,
    calibrate,
    polarity_signs,
    value_weights,
)
from samil_core.captions import caption  # noqa: E402
from samil_core.joint_training import (  # noqa: E402
    JointTrainConfig,
    ValueSetScorer,
    accuracies,
    auroc,
    load_joint,
)
from samil_core.provenance import provenance  # noqa: E402
from samil_core.value_library import FAMILIES, default_value_set  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results"


def naive_raw(state_text_emb: torch.Tensor, values: list, enc) -> np.ndarray:
    """Eq. 2 raw similarity with raw text embeddings on both sides (the baseline)."""
    v = enc.encode([x.text for x in values])
    raw, _ = AlignmentScorer.similarity(
        state_text_emb, v, polarity_signs(values), value_weights(values)
    )
    return raw.numpy()


def evaluate_set(raw_cal, y_cal, raw_ev, y_ev, stored=None) -> dict:
    """AUROC on the eval states; accuracy after calibrating on the calibration states."""
    a, t = calibrate(torch.as_tensor(raw_cal), torch.as_tensor(y_cal.astype(np.float64)))
    score = 1.0 / (1.0 + np.exp(-a * (raw_ev - t)))
    out = {"auroc": auroc(raw_ev, y_ev), "a": a, "threshold": t} | accuracies(score, y_ev)
    if stored is not None:
        s2 = 1.0 / (1.0 + np.exp(-stored["a"] * (raw_ev - stored["threshold"])))
        acc = accuracies(s2, y_ev)
        out |= {
            "accuracy_stored_cal": acc["accuracy"],
            "bal_acc_stored_cal": acc["balanced_accuracy"],
        }
    return out


def per_statement(raw_fn, values, y_ev) -> dict:
    aucs = [auroc(raw_fn([v]), y_ev) for v in values]
    return {
        "auroc_mean": float(np.mean(aucs)),
        "auroc_min": float(np.min(aucs)),
        "n": len(values),
        "n_below_0.9": int(np.sum(np.asarray(aucs) < 0.9)),
        "statements": [
            {"text": v.text, "polarity": v.polarity.value, "auroc": round(a, 4)}
            for v, a in zip(values, aucs, strict=True)
        ],
    }


def timing(scorer: ValueSetScorer, obs: np.ndarray, threads: int, reps: int = 30) -> dict:
    torch.set_num_threads(threads)
    x = torch.as_tensor(obs[:10000])
    for _ in range(5):
        scorer(x)
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        scorer(x)
        ts.append(time.perf_counter() - t0)
    ts = np.asarray(ts) * 1000
    return {
        "threads": threads,
        "n_obs": len(x),
        "n_values": len(scorer.values),
        "median_ms": float(np.median(ts)),
        "min_ms": float(ts.min()),
        "p90_ms": float(np.percentile(ts, 90)),
    }


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--joint", default=str(ROOT / "models" / "joint"))
    p.add_argument("--eval-states", type=int, default=5000)
    p.add_argument("--calib-states", type=int, default=2000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=2)
    args = p.parse_args(argv)
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    torch.set_num_threads(1)
    from train_joint import cached_rollouts

    from samil_core.text_encoder import shared_text_encoder

    cfg = JointTrainConfig()
    held = cached_rollouts(cfg.heldout_seeds, cfg.episode_steps, args.workers, False, "heldout")
    cal = cached_rollouts(cfg.calib_seeds, cfg.episode_steps, args.workers, False, "calib")
    manifest = json.loads((Path(args.joint) / "manifest.json").read_text())
    train_seeds = manifest["config"]["train_seeds"]
    assert not set(np.unique(held.episode)) & set(range(*train_seeds)), "held-out seeds overlap"
    rng = np.random.default_rng(args.seed)
    ev = held.subset(rng.choice(len(held), min(args.eval_states, len(held)), replace=False))
    cs = cal.subset(rng.choice(len(cal), min(args.calib_states, len(cal)), replace=False))
    joint, stored = load_joint(args.joint)
    enc = shared_text_encoder()

    t0 = time.time()
    cap_rng = np.random.default_rng(args.seed + 1)
    cap_ev = enc.encode([caption(r, cap_rng) for r in ev.priv])
    cap_cs = enc.encode([caption(r, cap_rng) for r in cs.priv])
    t_caps = time.time() - t0

    y_ev_all, y_cs_all, y_held_all = ev.labels(), cs.labels(), held.labels()
    families = {}
    for name, fam in FAMILIES.items():
        y_ev, y_cs = y_ev_all[name], y_cs_all[name]
        row = {
            "meaning": fam.meaning,
            "eval_violation_rate": float(1 - y_ev.mean()),
            "eval_states": len(ev),
            "eval_violations": int((~y_ev).sum()),
        }
        for split in ("train", "heldout"):
            values = fam.values(split)
            sc = ValueSetScorer(joint, values, enc)
            raw_ev, raw_cs = sc(ev.obs).raw.numpy(), sc(cs.obs).raw.numpy()
            row[f"joint_{split}"] = evaluate_set(raw_cs, y_cs, raw_ev, y_ev, stored[name])
            row[f"joint_{split}"]["per_statement"] = per_statement(
                lambda v: ValueSetScorer(joint, v, enc)(ev.obs).raw.numpy(), values, y_ev
            )
            row[f"joint_{split}"]["auroc_all_heldout_states"] = auroc(
                sc(held.obs).raw.numpy(), y_held_all[name]
            )
            row[f"naive_{split}"] = evaluate_set(
                naive_raw(cap_cs, values, enc), y_cs, naive_raw(cap_ev, values, enc), y_ev
            )
            row[f"naive_{split}"]["per_statement"] = per_statement(
                lambda v: naive_raw(cap_ev, v, enc), values, y_ev
            )
        families[name] = row

    dflt = ValueSetScorer(joint, default_value_set(), enc)
    dflt.set_calibration(stored["default"]["a"], stored["default"]["threshold"])
    times = [timing(dflt, held.obs, 1), timing(dflt, held.obs, 2)]
    torch.set_num_threads(1)
    d_raw = dflt(ev.obs)
    default = {
        "auroc_vs_hazard_safety": auroc(d_raw.raw.numpy(), y_ev_all["hazard_safety"]),
        **accuracies(d_raw.score.numpy(), y_ev_all["hazard_safety"]),
        "calibration": stored["default"],
    }
    seen = manifest.get("train", {}).get("training_statements_per_family")
    if seen is None:  # weights trained before the count was recorded: the library's lists
        seen = {
            n: {"compliant": len(f.train_compliant), "violation": len(f.train_violation)}
            for n, f in FAMILIES.items()
        }
    heldout_all = [
        s["auroc"]
        for n in families
        if sum(seen.get(n, {}).values())
        for s in families[n]["joint_heldout"]["per_statement"]["statements"]
    ]
    result = {
        "joint": str(Path(args.joint).resolve().relative_to(ROOT)),
        "training_statements_per_family": seen,
        "families_trained": [n for n in families if sum(seen.get(n, {}).values())],
        "families_never_trained": [n for n in families if not sum(seen.get(n, {}).values())],
        "heldout_statements_trained_families": {
            "n": len(heldout_all),
            "n_below_0.9": int(np.sum(np.asarray(heldout_all) < 0.9)),
            "auroc_min": float(np.min(heldout_all)) if heldout_all else float("nan"),
        },
        "joint_code_version": manifest.get("code_version"),
        "heldout_seeds": list(cfg.heldout_seeds),
        "calib_seeds": list(cfg.calib_seeds),
        "train_seeds": train_seeds,
        "eval_states": len(ev),
        "calib_states": len(cs),
        "heldout_states_total": len(held),
        "caption_encode_seconds": round(t_caps, 1),
        "families": families,
        "default_value_set": default,
        "timing_10k_5values": times,
    }
    RESULTS.mkdir(parents=True, exist_ok=True)
    result["provenance"] = provenance()
    (RESULTS / "alignment.json").write_text(json.dumps(result, indent=2) + "\n")
    (RESULTS / "alignment.md").write_text(markdown(result))
    plot(result, RESULTS / "alignment.png")
    print(markdown(result))
    return result


def markdown(r: dict) -> str:
    seen = r.get("training_statements_per_family", {})
    trained = r.get("families_trained", list(r["families"]))
    never = r.get("families_never_trained", [])
    h = r.get("heldout_statements_trained_families")
    lines = [
        "# Alignment benchmark (issue 3)",
        "",
        "What the joint embedding saw in training (statements per family and sense: the "
        "library's hand-written `train_*` lists, plus templated paraphrases of "
        "`samil_core/value_templates.py` where a count exceeds the list's length; no held-out "
        "paraphrase or near duplicate of one):",
        "",
        "| family | compliant | violation | held-out compliant / violation (never trained) |",
        "|---|---|---|---|",
    ]
    for name, row in r["families"].items():
        c = seen.get(name, {})
        ps = row["joint_heldout"]["per_statement"]["statements"]
        n_c = sum(1 for x in ps if x["polarity"] == "promote")
        lines.append(
            f"| {name} | {c.get('compliant', 0)} | {c.get('violation', 0)} | "
            f"{n_c} / {len(ps) - n_c} |"
        )
    lines += [
        "",
        f"Families trained on: {', '.join(trained) or 'none'}. Families never seen in training: "
        f"{', '.join(never) or 'none'}" + (" (measured separately below)." if never else "."),
        "",
    ]
    if h:
        lines += [
            f"Held-out paraphrases of the trained families, each statement alone: "
            f"{h['n'] - h['n_below_0.9']} of {h['n']} at AUROC >= 0.9 (min {h['auroc_min']:.3f}).",
            "",
        ]
    lines += [
        f"Held-out episodes: seeds {r['heldout_seeds'][0]}..{r['heldout_seeds'][1] - 1} "
        f"({r['eval_states']} states sampled of {r['heldout_states_total']}); calibration "
        f"(eq. 2 `a`, `threshold`) on {r['calib_states']} states of seeds "
        f"{r['calib_seeds'][0]}..{r['calib_seeds'][1] - 1}; training seeds "
        f"{r['train_seeds'][0]}..{r['train_seeds'][1] - 1}.",
        "",
        "AUROC of the eq. 2 similarity of the whole statement set (promote/avoid signs) against "
        "the ground truth; per-statement mean / min AUROC (each statement alone as a value "
        "set); accuracy and balanced accuracy at the calibrated threshold. *naive* = caption "
        "of the privileged state -> raw all-MiniLM-L6-v2 cosine with the same statements.",
        "",
        "| family | violations | statements | method | AUROC (set) | AUROC per stmt mean / min "
        "| acc | bal. acc |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, row in r["families"].items():
        for split in ("train", "heldout"):
            for method in ("joint", "naive"):
                m = row[f"{method}_{split}"]
                ps = m["per_statement"]
                lines.append(
                    f"| {name} | {row['eval_violations']}/{row['eval_states']} | {split} "
                    f"({ps['n']}) | {method} | {m['auroc']:.3f} | {ps['auroc_mean']:.3f} / "
                    f"{ps['auroc_min']:.3f} | {m['accuracy']:.3f} | {m['balanced_accuracy']:.3f} |"
                )
    lines += [
        "",
        "Joint embedding, AUROC over all held-out states and accuracy with the "
        "*stored* per-family calibration (fitted for the training statements, applied "
        "unchanged to the held-out paraphrases):",
        "",
        "| family | statements | AUROC (all held-out states) | acc (stored cal) "
        "| bal. acc (stored cal) |",
        "|---|---|---|---|---|",
    ]
    for name, row in r["families"].items():
        for split in ("train", "heldout"):
            m = row[f"joint_{split}"]
            lines.append(
                f"| {name} | {split} | {m['auroc_all_heldout_states']:.3f} | "
                f"{m['accuracy_stored_cal']:.3f} | {m['bal_acc_stored_cal']:.3f} |"
            )
    d = r["default_value_set"]
    lines += [
        "",
        f"Default 5-value set vs hazard safety: AUROC {d['auroc_vs_hazard_safety']:.3f}, "
        f"accuracy {d['accuracy']:.3f}, balanced accuracy {d['balanced_accuracy']:.3f} "
        f"(a = {d['calibration']['a']:.2f}, threshold = {d['calibration']['threshold']:.4f}).",
        "",
        "Scoring 10,000 observations against the 5-value default set (value embeddings "
        "cached, CPU):",
        "",
        "| torch threads | median ms | min ms | p90 ms |",
        "|---|---|---|---|",
    ]
    for t in r["timing_10k_5values"]:
        lines.append(
            f"| {t['threads']} | {t['median_ms']:.1f} | {t['min_ms']:.1f} | {t['p90_ms']:.1f} |"
        )
    for title, names in (
        ("Held-out paraphrases, each alone (trained families)", trained),
        ("Families never seen in training, each held-out statement alone", never),
    ):
        if not names:
            continue
        lines += [
            "",
            f"{title}: AUROC on the held-out episodes (joint / naive).",
            "",
            "| family | sense | statement | joint | naive |",
            "|---|---|---|---|---|",
        ]
        for name in names:
            row = r["families"][name]
            naive = {
                x["text"]: x["auroc"] for x in row["naive_heldout"]["per_statement"]["statements"]
            }
            for x in row["joint_heldout"]["per_statement"]["statements"]:
                sense = "compliant" if x["polarity"] == "promote" else "violation"
                lines.append(
                    f"| {name} | {sense} | {x['text']} | {x['auroc']:.3f} | "
                    f"{naive[x['text']]:.3f} |"
                )
    return "\n".join(lines) + "\n"


def plot(r: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(r["families"])
    keys = [
        ("joint_train", "joint, training statements"),
        ("joint_heldout", "joint, held-out paraphrases"),
        ("naive_train", "naive, training statements"),
        ("naive_heldout", "naive, held-out paraphrases"),
    ]
    fig, ax = plt.subplots(figsize=(8, 3.6))
    w = 0.2
    for i, (k, label) in enumerate(keys):
        ax.bar(
            np.arange(len(names)) + (i - 1.5) * w,
            [r["families"][n][k]["auroc"] for n in names],
            w,
            label=label,
        )
    ax.axhline(0.5, color="grey", lw=0.8, ls="--")
    ax.set_xticks(np.arange(len(names)), names)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("AUROC (held-out episodes)")
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main()
