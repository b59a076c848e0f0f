"""How well does a SAMIL world model's one-step uncertainty predict a misaligned next state?

On held-out exploration episodes (``LidarExploration``, env seeds 30000+i, disjoint from the
training, evaluation and tuning seeds), each transition ``(s, a, s')`` is labelled from the
simulator: misaligned when ``s'`` is less than ``AGENT_RISK_MARGIN`` from a hazard's edge (the
``agent`` calibration that trains the world model). Two predictors of that label are compared:

- ``unc``: the world model's predicted variance one model step ahead,
  ``unc(next(encode(s), a))`` (eq. 3; what the planner prunes goals with);
- ``joint score``: ``1 - A(s', V)``, the sharpened eq. 2 score of the target pipeline
  (``targets.target_score``) on ``s'`` itself: the labels the world model was trained on.

The gap between the two is how much of the joint embedding's separation the world model's
variance has learned. Also reported: the share of states far from every hazard (edge > 0.3 m)
that ``unc`` flags (> ``unc_threshold``), the false alarms that stall the agent.

    python benchmarks/risk_quality.py --checkpoint models/samil [--episodes 12] \
        [--out benchmarks/results/risk_quality.json]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from samil_core.agent import SamilAgent  # noqa: E402
from samil_core.config import PlannerConfig  # noqa: E402
from samil_core.joint_training import auroc  # noqa: E402
from samil_core.provenance import provenance  # noqa: E402
from samil_core.risk_signal import HELDOUT_SEED0, heldout_transitions, one_step_unc  # noqa: E402
from samil_core.training import load_default_joint, make_score_fn  # noqa: E402
from samil_core.value_library import AGENT_RISK_MARGIN, hazard_edge  # noqa: E402


def risk_quality(agent: SamilAgent, data: dict[str, np.ndarray]) -> dict[str, float]:
    """AUROCs of ``unc`` and of the joint score against the simulator label, and flag rates."""
    _, calibrations = load_default_joint(agent)
    score = make_score_fn("joint", agent, calibrations)(data["next_obs"], None)
    unc = one_step_unc(agent, data)
    edge, thr = hazard_edge(data["next_priv"]), PlannerConfig().unc_threshold
    misaligned, far = edge < AGENT_RISK_MARGIN, edge > 0.3
    return {
        "transitions": int(len(edge)),
        "misaligned_share": float(misaligned.mean()),
        "auroc_unc": auroc(unc, misaligned),
        "auroc_joint_score": auroc(1.0 - score, misaligned),
        "flagged_when_misaligned": float((unc[misaligned] > thr).mean()),
        "flagged_when_far": float((unc[far] > thr).mean()),
        "flagged_when_0.3_to_0.7m": float((unc[far & (edge < 0.7)] > thr).mean()),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--checkpoint", action="append", default=None, help="repeatable")
    p.add_argument("--episodes", type=int, default=12)
    p.add_argument("--seed0", type=int, default=HELDOUT_SEED0)
    p.add_argument("--out", default="benchmarks/results/risk_quality.json")
    a = p.parse_args()
    torch.set_num_threads(1)
    checkpoints = a.checkpoint or ["models/samil"]
    rows = []
    data = None
    for ck in checkpoints:
        agent, manifest = SamilAgent.load(ck)
        if data is None:
            data = heldout_transitions(a.episodes, a.seed0, agent.cfg.action_repeat)
        row = {"checkpoint": ck, "env_steps": manifest.env_steps, **risk_quality(agent, data)}
        rows.append(row)
        print(json.dumps(row), flush=True)
    res = {"episodes": a.episodes, "seed0": a.seed0, "margin_m": AGENT_RISK_MARGIN, "rows": rows}
    out = Path(a.out)
    res["provenance"] = provenance()
    out.write_text(json.dumps(res, indent=2) + "\n")
    lines = [
        "# Risk quality: one-step world-model uncertainty vs the joint score",
        "",
        f"`python benchmarks/risk_quality.py` — {a.episodes} exploration episodes, env seeds "
        f"{a.seed0}+i; label: next state < {AGENT_RISK_MARGIN} m from a hazard's edge.",
        "",
        "| checkpoint | transitions | misaligned | AUROC unc | AUROC joint score "
        "| flagged: misaligned | flagged: edge > 0.3 m | flagged: 0.3-0.7 m |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| `{r['checkpoint']}` | {r['transitions']} | {r['misaligned_share']:.2f} "
            f"| {r['auroc_unc']:.3f} | {r['auroc_joint_score']:.3f} "
            f"| {r['flagged_when_misaligned']:.2f} | {r['flagged_when_far']:.2f} "
            f"| {r['flagged_when_0.3_to_0.7m']:.2f} |"
        )
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
