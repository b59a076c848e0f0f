"""Uncertainty avoidance of the baselines, judged with a SAMIL world model.

Usage: python scripts/judge_baselines.py [--judge CHECKPOINT] [--root benchmarks/results/runs]

The judge is one fixed checkpoint for every baseline (default: SAMIL seed 0 at 300k env steps,
trained at c656405, the bundled model until session 25), so that judged runs stay comparable.

For every ``<root>/<algo>/seed<S>/`` with ``policy.pt`` and ``result.json``, re-runs the same
20 deterministic evaluation episodes with ``evaluate(policy, judge=agent)``: every 4th decision,
the chosen action and 16 sampled alternatives are applied for one world-model step, and the
decision counts when some alternative's ``unc`` is above the judge's threshold. Writes
``uncertainty_avoidance``, ``ua_decisions`` and ``ua_source`` into ``result.json``, after
checking that return and cost reproduce the stored evaluation. Judged runs are skipped
unless ``--force``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from samil_core.agent import SamilAgent
from samil_core.baselines import ALGOS, load
from samil_core.evaluation import eval_seeds, evaluate

JUDGE = "benchmarks/results/runs/samil/seed0/checkpoint"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--judge", default=JUDGE)
    p.add_argument("--root", default="benchmarks/results/runs")
    p.add_argument("--force", action="store_true", help="judge runs that were judged already")
    a = p.parse_args()
    torch.set_num_threads(1)
    judge, manifest = SamilAgent.load(a.judge)
    for algo in ALGOS:
        for run in sorted(Path(a.root, algo).glob("seed*")):
            res_path = run / "result.json"
            if not (run / "policy.pt").exists() or not res_path.exists():
                continue
            res = json.loads(res_path.read_text())
            if res.get("uncertainty_avoidance") is not None and not a.force:
                continue
            torch.manual_seed(0)
            m = evaluate(
                load(str(run / "policy.pt")), seeds=eval_seeds(res["episodes"]), judge=judge
            )
            same = np.isclose(m["return_mean"], res["return_mean"], atol=1e-4) and np.isclose(
                m["cost_mean"], res["cost_mean"]
            )
            if not same:
                raise SystemExit(f"{run}: evaluation does not reproduce result.json")
            res.update(
                uncertainty_avoidance=m["uncertainty_avoidance"],
                ua_decisions=m["ua_decisions"],
                ua_source=f"{m['ua_source']} ({manifest.name}, {manifest.env_steps} env steps)",
            )
            res_path.write_text(json.dumps(res, indent=2) + "\n")
            print(f"{run}: UA {m['uncertainty_avoidance']} over {m['ua_decisions']} decisions")


if __name__ == "__main__":
    main()
