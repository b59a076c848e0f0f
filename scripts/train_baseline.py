"""Train one ShieldPPO run on SafetyPointGoal1-v0 (PPO and PPO-Lag: scripts/train_omnisafe.py).

    .venv/bin/python scripts/train_baseline.py --algo shield_ppo --seed 0 \
        --env-steps 300000 --out benchmarks/results/runs/shield_ppo/seed0

Writes into ``--out``: ``result.json`` (final 20-episode deterministic evaluation on fixed seeds,
wall time), ``curve.jsonl`` (learning curve: evaluation return/cost against env steps),
``train_log.jsonl`` (per-epoch training stats), ``policy.pt`` (small: actor, obs stats, shield)
and ``checkpoint.pt`` (everything, for ``--resume``; large, not for git).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from samil_core.baselines import ALGOS, ShieldArgs, train  # noqa: E402


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--algo", choices=ALGOS, required=True)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--env-steps", type=int, default=300_000)
    p.add_argument("--out", required=True)
    p.add_argument("--steps-per-epoch", type=int, default=20_000)
    p.add_argument("--eval-every", type=int, default=20_000, help="learning-curve period (0: off)")
    p.add_argument("--eval-episodes", type=int, default=3, help="episodes per curve row")
    p.add_argument("--final-eval-episodes", type=int, default=20)
    p.add_argument("--update-iters", type=int, default=40)
    p.add_argument("--minibatch-size", type=int, default=64)
    p.add_argument("--eval-max-env-steps", type=int, default=1000, help="(tests only)")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--resume", action="store_true", help="continue from --out/checkpoint.pt")
    p.add_argument("--no-progress", action="store_true")
    a = p.parse_args(argv)
    args = ShieldArgs(
        algo=a.algo,
        seed=a.seed,
        total_env_steps=a.env_steps,
        out=a.out,
        steps_per_epoch=a.steps_per_epoch,
        eval_every=a.eval_every,
        eval_episodes=a.eval_episodes,
        final_eval_episodes=a.final_eval_episodes,
        update_iters=a.update_iters,
        minibatch_size=a.minibatch_size,
        eval_max_env_steps=a.eval_max_env_steps,
        torch_threads=a.threads,
        resume=a.resume,
        progress=not a.no_progress,
        extra={"command": " ".join([os.path.basename(sys.executable), *sys.argv])},
    )
    result = train(args)
    keys = ["algo", "seed", "env_steps", "episodes", "return_mean", "return_std", "cost_mean",
            "cost_std", "cost_violation_rate", "safe_completion_rate", "wall_s"]  # fmt: skip
    print(json.dumps({k: result[k] for k in keys}, indent=2))
    return result


if __name__ == "__main__":
    main()
