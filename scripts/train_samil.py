"""Train one SAMIL agent on SafetyPointGoal1-v0.

Usage: python scripts/train_samil.py --seed 0 --env-steps 300000 [--quick] [--ensemble 5]
Writes benchmarks/results/runs/samil/seed<S>/{result.json,curve.jsonl,train_log.jsonl} and
runs/samil/seed<S>/{state.pt,checkpoint/}; resumes from state.pt when it exists.
"""

from __future__ import annotations

import argparse
import json

from samil_core.config import ModelConfig, parse_overrides
from samil_core.training import TrainArgs, train


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--env-steps", type=int, default=None)
    p.add_argument("--out", default=None, help="small result files")
    p.add_argument("--work", default=None, help="state.pt and checkpoint/")
    p.add_argument("--score-source", default="joint", choices=["joint", "privileged"])
    p.add_argument("--quick", action="store_true", help="a few-minute end-to-end run")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--updates-per-chunk", type=int, default=None, help="world-model updates")
    p.add_argument(
        "--collect-set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="planner setting while collecting data (the session-5 runs:"
        " intuitive_choice=prior, defer_escape=false)",
    )
    p.add_argument("--prior-epochs", type=int, default=None)
    p.add_argument("--final-distill-states", type=int, default=None)
    p.add_argument(
        "--snapshot-at",
        type=int,
        action="append",
        default=[],
        metavar="ENV_STEPS",
        help="also save the agent to <work>/checkpoint_<ENV_STEPS> when the run passes it",
    )
    p.add_argument(
        "--ensemble",
        type=int,
        default=None,
        metavar="N",
        help="the PETS-style ablation: N >= 2 world models on unobfuscated targets, risk ="
        " their disagreement plus the value set applied at plan time (default 0: one"
        " aleatoric world model, eq. 3)",
    )
    a = p.parse_args()
    kw = {"seed": a.seed, "score_source": a.score_source, "progress": not a.no_progress}
    if a.env_steps is not None:
        kw["env_steps"] = a.env_steps
    root = "benchmarks/results/quick/runs" if a.quick else "benchmarks/results/runs"
    kw["out"] = a.out or f"{root}/samil/seed{a.seed}"
    kw["work"] = a.work or f"runs/samil{'-quick' if a.quick else ''}/seed{a.seed}"
    for name in ("updates_per_chunk", "prior_epochs", "final_distill_states"):
        if getattr(a, name) is not None:
            kw[name] = getattr(a, name)
    kw["snapshot_at"] = tuple(a.snapshot_at)
    args = TrainArgs.quick(**kw) if a.quick else TrainArgs(**kw)
    if a.ensemble is not None:
        try:
            ModelConfig(ensemble=a.ensemble)
        except ValueError as e:
            p.error(str(e))
        args.model_config = {**args.model_config, "ensemble": a.ensemble}
    try:
        args.collect_planner = {**args.collect_planner, **parse_overrides(a.collect_set)}
    except ValueError as e:
        p.error(str(e))
    metrics = train(args)
    print(json.dumps({k: v for k, v in metrics.items() if not isinstance(v, list)}, indent=2))


if __name__ == "__main__":
    main()
