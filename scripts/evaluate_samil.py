"""Evaluate a SAMIL checkpoint on fixed seeds, optionally with act-time settings overridden.

Usage:
    python scripts/evaluate_samil.py --checkpoint runs/samil/seed0/checkpoint --episodes 20 \
        [--seed0 10000] [--set unc_threshold=0.35 --set mpc_unc_barrier=100] [--out result.json]

Act-time settings (``SamilConfig`` fields such as ``unc_threshold``, ``mpc_unc_weight``,
``mpc_unc_barrier``, ``simulations``, ``steer_when_safe``) change planning only, not the
trained weights. Tune them on seeds disjoint from the evaluation seeds (10000 + i), e.g.
``--seed0 20000``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import torch

from samil_core.agent import SamilAgent
from samil_core.evaluation import eval_seeds, evaluate


def parse_overrides(items: list[str], cfg: object) -> dict:
    out = {}
    for item in items:
        key, _, raw = item.partition("=")
        if not hasattr(cfg, key):
            raise SystemExit(f"unknown setting {key!r}")
        kind = type(getattr(cfg, key))
        if kind is bool:
            if raw.lower() not in ("true", "false", "1", "0"):
                raise SystemExit(f"{key} takes true or false, got {raw!r}")
            out[key] = raw.lower() in ("true", "1")
        else:
            out[key] = kind(raw)
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--checkpoint", default="models/samil")
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--seed0", type=int, default=10000)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--mode", default="auto", choices=["auto", "intuitive", "deliberate"])
    p.add_argument("--torch-seed", type=int, default=0)
    p.add_argument("--out", default=None, help="write the metrics JSON here")
    p.add_argument("--merge", default=None, help="a training result.json to take wall times from")
    a = p.parse_args()
    torch.set_num_threads(1)
    agent, manifest = SamilAgent.load(a.checkpoint)
    overrides = parse_overrides(a.set, agent.cfg)
    agent.cfg = dataclasses.replace(agent.cfg, **overrides)
    torch.manual_seed(a.torch_seed)
    t0 = time.time()
    m = evaluate(agent, seeds=eval_seeds(a.episodes, a.seed0), mode=a.mode, progress=True)
    m.update(
        checkpoint=a.checkpoint,
        env_steps=manifest.env_steps,
        seed=manifest.seed,
        overrides=overrides,
        mode=a.mode,
        unc_threshold=agent.cfg.unc_threshold,
        eval_seeds=[a.seed0, a.seed0 + a.episodes - 1],
        eval_wall_s=round(time.time() - t0, 1),
    )
    if a.merge:
        train = json.loads(Path(a.merge).read_text())
        m["train_wall_s"] = train.get("train_wall_s")
        m["wall_s"] = round((train.get("train_wall_s") or 0) + m["eval_wall_s"], 1)
        m["score_source"] = train.get("score_source")
    summary = {k: v for k, v in m.items() if not isinstance(v, list)}
    print(json.dumps(summary, indent=2, default=float))
    if a.out:
        Path(a.out).write_text(json.dumps(m, indent=2, default=float) + "\n")


if __name__ == "__main__":
    main()
