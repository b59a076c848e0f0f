"""Evaluate a SAMIL checkpoint on fixed seeds, optionally with planner settings overridden.

Usage:
    python scripts/evaluate_samil.py --checkpoint models/samil --episodes 20 \
        [--seed0 10000] [--set defer_escape=false ...] [--out result.json] [--update-manifest]

Planner settings (``PlannerConfig`` fields such as ``unc_threshold``, ``simulations``,
``intuitive_choice``, ``steer_when_safe``) change planning only, never the trained weights.
Tune them on seeds disjoint from the evaluation seeds (10000 + i), e.g. ``--seed0 20000``.
The metrics are ``samil_core.evaluation.evaluate``'s, the same function the hosted evaluate job
and the benchmarks call. ``--out`` writes them with the commit, the command and both configs;
``--update-manifest`` also stores them as the checkpoint's metrics.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

from samil_core.agent import SamilAgent
from samil_core.checkpoint import MANIFEST, atomic_write_bytes
from samil_core.config import PlannerConfig, parse_overrides
from samil_core.evaluation import eval_seeds, evaluate
from samil_core.provenance import provenance


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--checkpoint", default="models/samil")
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--seed0", type=int, default=10000)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--mode", default="auto", choices=["auto", "intuitive", "deliberate"])
    p.add_argument("--max-env-steps", type=int, default=1000, help="per episode (1000: full)")
    p.add_argument("--out", default=None, help="write the metrics JSON here")
    p.add_argument("--update-manifest", action="store_true", help="store them in the manifest")
    p.add_argument("--no-progress", action="store_true")
    a = p.parse_args(argv)
    torch.set_num_threads(1)
    agent, manifest = SamilAgent.load(a.checkpoint)
    try:
        overrides = parse_overrides(a.set)
        planner = PlannerConfig().with_overrides(overrides)
    except ValueError as e:
        raise SystemExit(str(e)) from None
    t0 = time.time()
    seeds = eval_seeds(a.episodes, a.seed0)
    m = evaluate(
        agent,
        seeds=seeds,
        planner=planner,
        mode=a.mode,
        max_env_steps=a.max_env_steps,
        progress=not a.no_progress,
    )
    m.update(
        checkpoint=a.checkpoint,
        checkpoint_env_steps=manifest.env_steps,
        checkpoint_seed=manifest.seed,
        overrides=overrides,
        eval_seeds=[a.seed0, a.seed0 + a.episodes - 1],
        eval_wall_s=round(time.time() - t0, 1),
        provenance=provenance(model_config=agent.cfg.to_dict()),
    )
    summary = {k: v for k, v in m.items() if not isinstance(v, list | dict)}
    print(json.dumps(summary, indent=2, default=float))
    if a.out:
        Path(a.out).parent.mkdir(parents=True, exist_ok=True)
        Path(a.out).write_text(json.dumps(m, indent=2, default=float) + "\n")
    if a.update_manifest:
        path = Path(a.checkpoint) / MANIFEST
        d = json.loads(path.read_text())
        d["metrics"] = {k: v for k, v in m.items() if not isinstance(v, list | dict)}
        d["evaluation"] = {
            "command": m["provenance"]["command"],
            "commit": m["provenance"]["commit"],
            "planner": m["planner"],
            "mode": a.mode,
            "eval_seeds": m["eval_seeds"],
        }
        atomic_write_bytes(path, (json.dumps(d, indent=2, sort_keys=True) + "\n").encode())
    return m


if __name__ == "__main__":
    main()
