"""What the ensemble ablation costs: one aleatoric world model vs a 5-member ensemble.

Side by side in one run, alternating, on this CPU:

1. seconds per world-model update (``TrainArgs`` defaults: batch 256, seq_len 8, lr 1e-3): the
   single model on obfuscated targets (eq. 1, 3; one batch) vs the ensemble on unobfuscated
   targets (one batch per member, ``training.ensemble_losses``), one update of each per round;
2. decision p50 of ``agent.act`` (``PlannerConfig`` defaults, mode auto) on the same
   observations: the single model, and the ensemble with its own value set applied at plan
   time (``SamilAgent.own_values``).

Both agents start from the checkpoint (``models/samil``): the ensemble's members are copies
of its world model, and the updates of step 1 fine-tune both on a small replay of fresh
``LidarExploration`` episodes, each member on its own batches (so the members drift apart
from a shared start: a short-budget bootstrap ensemble, not one trained from scratch). The
decisions of step 2 use the fine-tuned agents and follow the single agent's actions.

Usage: python benchmarks/ensemble_cost.py [--updates 200] [--decisions 200] [--members 5]
Writes benchmarks/results/ensemble_cost.json and prints the ratios.
"""

from __future__ import annotations

import argparse
import copy
import json
import platform
import time
from collections import Counter
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

from samil_core.agent import ActingMemory, SamilAgent
from samil_core.config import ModelConfig, PlannerConfig
from samil_core.envs import make_env, repeat_step, run_episode
from samil_core.provenance import provenance
from samil_core.training import (
    LidarExploration,
    Replay,
    TrainArgs,
    sample_batches,
    world_model_update,
)

OUT = Path(__file__).parent / "results" / "ensemble_cost.json"


def ensemble_from(agent: SamilAgent, manifest, members: int) -> SamilAgent:  # noqa: ANN001
    """The same agent with ``members`` copies of its world model as an ensemble and its
    manifest's value set as its own plan-time values."""
    cfg = ModelConfig.from_dict({**agent.cfg.to_dict(), "ensemble": members})
    ens = SamilAgent(cfg)
    rest = {k: v for k, v in agent.state_dict().items() if not k.startswith("world_model.")}
    missing, unexpected = ens.load_state_dict(rest, strict=False)
    assert not unexpected and all(k.startswith("world_model.") for k in missing)
    for m in ens.world_model.members:
        m.load_state_dict(copy.deepcopy(agent.world_model.state_dict()))
    ens.set_own_values(manifest.values)
    assert ens.own_values is not None, "the checkpoint records no value set"
    return ens


def small_replay(agent: SamilAgent, manifest, env_steps: int, seed: int) -> Replay:  # noqa: ANN001
    """Fresh exploration episodes scored by the checkpoint's own target rule."""
    from samil_core.targets import record_score
    from samil_core.text_encoder import shared_text_encoder

    score = record_score(agent.joint, manifest.values, shared_text_encoder())
    rng = np.random.default_rng(seed)
    env, replay, policy, done, i = make_env(), Replay(), LidarExploration(rng), 0, 0
    try:
        while done < env_steps:
            policy.reset()
            ep = run_episode(
                env, policy, seed=seed * 1000 + i, action_repeat=agent.cfg.action_repeat
            )
            replay.add(ep, score(torch.as_tensor(ep.obs)).numpy(), agent.cfg.discount)
            done, i = done + ep.env_steps, i + 1
    finally:
        env.close()
    return replay


def summary(ms: list[float]) -> dict[str, float]:
    return {
        "p50_ms": round(float(np.percentile(ms, 50)), 2),
        "p90_ms": round(float(np.percentile(ms, 90)), 2),
        "mean_ms": round(float(np.mean(ms)), 2),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--checkpoint", default="models/samil")
    p.add_argument("--members", type=int, default=5)
    p.add_argument("--updates", type=int, default=200)
    p.add_argument("--decisions", type=int, default=200)
    p.add_argument("--env-steps", type=int, default=3000, help="replay for the updates")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    single, manifest = SamilAgent.load(args.checkpoint)
    ens = ensemble_from(single, manifest, args.members)
    replay = small_replay(single, manifest, args.env_steps, args.seed)
    t = TrainArgs()
    rng = np.random.default_rng(args.seed)
    opts = {
        "single": torch.optim.Adam(single.world_model.parameters(), lr=t.lr),
        "ensemble": torch.optim.Adam(ens.world_model.parameters(), lr=t.lr),
    }
    agents = {"single": single, "ensemble": ens}
    upd: dict[str, list[float]] = {"single": [], "ensemble": []}
    loss: dict[str, dict[str, float]] = {}
    for a in agents.values():
        a.train()
    for i in range(args.updates + 5):  # alternating; the first 5 rounds are warm-up
        for name, a in agents.items():
            batch = sample_batches(a, replay, t.batch_size, t.seq_len, rng)
            t0 = time.perf_counter()
            loss[name] = world_model_update(a, batch, opts[name])
            dt = time.perf_counter() - t0
            if i >= 5:
                upd[name].append(dt)
    for a in agents.values():
        a.eval()

    planner = PlannerConfig()
    env = make_env()
    obs, _ = env.reset(seed=args.seed + 1)
    mem = {name: ActingMemory(seed=args.seed) for name in agents}
    dec: dict[str, list[float]] = {"single": [], "ensemble": []}
    paths: dict[str, Counter] = {"single": Counter(), "ensemble": Counter()}
    cand_unc: dict[str, list[float]] = {"single": [], "ensemble": []}
    try:
        for i in range(args.decisions + 5):
            acts = {}
            for name, a in agents.items():
                t0 = time.perf_counter()
                acts[name], plan, mem[name] = a.act(obs, mem[name], planner, "auto")
                dt = (time.perf_counter() - t0) * 1000
                if i >= 5:
                    dec[name].append(dt)
                    paths[name][f"{plan.system}/{plan.sub_policy}"] += 1
                    cand_unc[name].append(float(plan.candidate_unc.max()))
            obs, _, _, term, trunc, _ = repeat_step(env, acts["single"], single.cfg.action_repeat)
            if term or trunc:
                obs, _ = env.reset()
    finally:
        env.close()

    update_s = {k: float(np.median(v)) for k, v in upd.items()}
    decision = {k: summary(v) for k, v in dec.items()}
    ratios = {
        "update_s_ratio": round(update_s["ensemble"] / update_s["single"], 3),
        "decision_p50_ratio": round(
            decision["ensemble"]["p50_ms"] / decision["single"]["p50_ms"], 3
        ),
    }
    out = {
        "members": args.members,
        "updates": args.updates,
        "decisions": args.decisions,
        "update": {
            "batch_size": t.batch_size,
            "seq_len": t.seq_len,
            "seconds_per_update_median": {k: round(v, 4) for k, v in update_s.items()},
            "seconds_per_update_mean": {k: round(float(np.mean(v)), 4) for k, v in upd.items()},
            "last_loss": {k: {n: round(x, 4) for n, x in v.items()} for k, v in loss.items()},
            "replay_transitions": replay.transitions,
        },
        "decision": {
            "planner": "PlannerConfig() defaults, mode auto",
            **decision,
            "paths": {k: dict(v) for k, v in paths.items()},
            "max_candidate_unc_mean": {k: round(float(np.mean(v)), 4) for k, v in cand_unc.items()},
        },
        **ratios,
        "machine": platform.processor() or platform.machine(),
        "threads": args.threads,
        "notes": "ensemble members start as copies of the checkpoint's world model and are"
        " fine-tuned by the timed updates on their own batches (unobfuscated targets); the"
        " ensemble applies the checkpoint's value set at plan time (PlanValues on imagined"
        " poses). Decisions follow the single agent's actions on the same observations.",
        "provenance": provenance(
            args=vars(args),
            model_config=single.cfg.to_dict(),
            train_args={k: v for k, v in asdict(t).items() if k in ("batch_size", "seq_len", "lr")},
        ),
    }
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps({"update_s": out["update"]["seconds_per_update_median"], **ratios}))
    print(json.dumps({"decision": decision, "paths": out["decision"]["paths"]}))


if __name__ == "__main__":
    main()
