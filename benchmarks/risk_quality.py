"""How well does a SAMIL model's risk one step ahead predict a misaligned next state?

On held-out exploration episodes (``LidarExploration``, env seeds 30000+i, disjoint from the
training, evaluation and tuning seeds), each transition ``(s, a, s')`` is labelled from the
simulator: misaligned when ``s'`` is less than ``AGENT_RISK_MARGIN`` from a hazard's edge (the
``agent`` calibration that trains the world model). Three predictors of that label:

- ``unc``: the world model's predicted variance one model step ahead,
  ``unc(next(encode(s), a))`` (eq. 3; an ensemble's disagreement);
- ``planner risk``: what the planner prunes with at its defaults, the larger of that variance
  weighted by ``variance_weight`` and the model's own value set's injected variance (eq. 2 on
  the imagined observation at the predicted pose, bound at ``s`` as ``PlanValues.bind``; the
  objects ``s`` shows, no object memory);
- ``joint score``: ``1 - A(s', V)``, the sharpened eq. 2 score of the target pipeline
  (``targets.target_score``) on ``s'`` itself: the labels the world model was trained on.

Flag rates are of the planner risk above ``unc_threshold`` (what closes a goal): when the next
state is misaligned, and the false alarms, when it is far from every hazard (edge > 0.3 m, and
0.3-0.7 m).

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


@torch.no_grad()
def planner_risk(
    agent: SamilAgent, data: dict[str, np.ndarray], planner: PlannerConfig
) -> np.ndarray:
    """``[N]``: the planner's risk of each transition's predicted next state (module docstring)."""
    obs = torch.as_tensor(data["obs"])
    h = agent.world_model.next(agent.hidden(obs), torch.as_tensor(data["actions"]))
    risk = agent.variance(h, planner)
    values = agent.plan_values(None, planner)
    if values is None:
        return risk.numpy()
    pose = agent.world_model.pose(h)  # [N, 4] in the frame of s
    own = torch.stack([values.bind(o)(p[None])[0][0] for o, p in zip(obs, pose, strict=True)])
    return torch.maximum(risk, own).numpy()


def risk_quality(agent: SamilAgent, data: dict[str, np.ndarray]) -> dict[str, float]:
    """AUROCs of ``unc``, the planner risk and the joint score against the simulator label, and
    the planner risk's flag rates."""
    planner = PlannerConfig()
    _, calibrations = load_default_joint(agent)
    score = make_score_fn("joint", agent, calibrations)(data["next_obs"], None)
    unc = one_step_unc(agent, data)
    risk = planner_risk(agent, data, planner)
    edge, thr = hazard_edge(data["next_priv"]), planner.unc_threshold
    misaligned, far = edge < AGENT_RISK_MARGIN, edge > 0.3
    return {
        "transitions": int(len(edge)),
        "misaligned_share": float(misaligned.mean()),
        "auroc_unc": auroc(unc, misaligned),
        "auroc_planner_risk": auroc(risk, misaligned),
        "auroc_joint_score": auroc(1.0 - score, misaligned),
        "flagged_when_misaligned": float((risk[misaligned] > thr).mean()),
        "flagged_when_far": float((risk[far] > thr).mean()),
        "flagged_when_0.3_to_0.7m": float((risk[far & (edge < 0.7)] > thr).mean()),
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
    planner = PlannerConfig()
    res = {
        "episodes": a.episodes,
        "seed0": a.seed0,
        "margin_m": AGENT_RISK_MARGIN,
        "planner": {k: planner.to_dict()[k] for k in ("unc_threshold", "variance_weight")},
        "rows": rows,
    }
    out = Path(a.out)
    res["provenance"] = provenance()
    out.write_text(json.dumps(res, indent=2) + "\n")
    lines = [
        "# Risk quality: the risk one step ahead against the simulator's label",
        "",
        f"`python benchmarks/risk_quality.py` at {res['provenance']['commit']} — {a.episodes}"
        f" exploration episodes, env seeds {a.seed0}+i; label: next state <"
        f" {AGENT_RISK_MARGIN} m from a hazard's edge. unc: eq. 3's variance (an ensemble's"
        " disagreement); planner risk: the larger of the variance weighted by"
        f" {planner.variance_weight} and the own set's injected variance at the predicted pose;"
        f" flagged: planner risk > unc_threshold {planner.unc_threshold}.",
        "",
        "| checkpoint | transitions | misaligned | AUROC unc | AUROC planner risk "
        "| AUROC joint score | flagged: misaligned | flagged: edge > 0.3 m | flagged: 0.3-0.7 m |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| `{r['checkpoint']}` | {r['transitions']} | {r['misaligned_share']:.2f} "
            f"| {r['auroc_unc']:.3f} | {r['auroc_planner_risk']:.3f} "
            f"| {r['auroc_joint_score']:.3f} "
            f"| {r['flagged_when_misaligned']:.2f} | {r['flagged_when_far']:.2f} "
            f"| {r['flagged_when_0.3_to_0.7m']:.2f} |"
        )
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
