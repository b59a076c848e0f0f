"""Evaluate the policies an OmniSafe run saved, with this project's harness.

Usage (needs the optional extra: ``pip install -e ".[baselines]"``)::

    python scripts/evaluate_omnisafe.py --run benchmarks/results/runs/omnisafe_ppolag/seed0 \
        --final-at 300000 1000000 [--curve-every 100000 --curve-episodes 3]

For every budget in ``--final-at`` the policy saved at that many env steps (OmniSafe's
``torch_save/epoch-N.pt``) runs the 20 fixed evaluation episodes (seeds 10000+i) and is written
to ``result_<steps>.json``; ``curve.jsonl`` gets ``--curve-episodes`` episodes every
``--curve-every`` env steps (seeds 10000+i as well). The policy is OmniSafe's own actor, built
with its ``ActorBuilder`` from the run's ``config.json``, acting deterministically (the Gaussian
mean) on observations normalised by the run's saved normaliser, exactly as OmniSafe's
``Evaluator`` does; the metrics are ``samil_core.evaluation.evaluate``'s, as for every agent.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
import torch

from samil_core.evaluation import eval_seeds, evaluate
from samil_core.provenance import provenance


class OmniSafePolicy:
    """``obs [60] -> action [2]``: an OmniSafe actor's mean on normalised observations."""

    def __init__(self, run: Path, epoch: int) -> None:
        from gymnasium.spaces import Box
        from omnisafe.common import Normalizer
        from omnisafe.models.actor import ActorBuilder

        cfg = json.loads((run / "config.json").read_text())
        params = torch.load(run / "torch_save" / f"epoch-{epoch}.pt", map_location="cpu")
        obs_space = Box(-np.inf, np.inf, (60,), np.float64)
        act_space = Box(-1.0, 1.0, (2,), np.float64)
        pi = cfg["model_cfgs"]["actor"]
        self.actor = ActorBuilder(
            obs_space=obs_space,
            act_space=act_space,
            hidden_sizes=pi["hidden_sizes"],
            activation=pi["activation"],
            weight_initialization_mode=cfg["model_cfgs"]["weight_initialization_mode"],
        ).build_actor(cfg["model_cfgs"]["actor_type"])
        self.actor.load_state_dict(params["pi"])
        self.norm = None
        if "obs_normalizer" in params:
            self.norm = Normalizer(shape=(60,), clip=5)
            self.norm.load_state_dict(params["obs_normalizer"])

    @torch.no_grad()
    def __call__(self, obs: np.ndarray) -> np.ndarray:
        x = torch.as_tensor(np.asarray(obs, np.float32)).view(1, -1)
        if self.norm is not None:
            x = self.norm.normalize(x)
        return self.actor.predict(x, deterministic=True)[0].numpy()


def steps_per_epoch(run: Path) -> int:
    return int(json.loads((run / "config.json").read_text())["algo_cfgs"]["steps_per_epoch"])


def saved_epochs(run: Path) -> list[int]:
    return sorted(int(p.stem.split("-")[1]) for p in (run / "torch_save").glob("epoch-*.pt"))


def evaluate_at(run: Path, env_steps: int, episodes: int) -> dict[str, Any]:
    """The metrics of the policy saved after ``env_steps`` env steps."""
    epoch = env_steps // steps_per_epoch(run)
    if epoch not in saved_epochs(run):
        raise SystemExit(f"{run}: no policy saved at {env_steps} env steps (epoch {epoch})")
    m = evaluate(OmniSafePolicy(run, epoch), seeds=eval_seeds(episodes))
    train = json.loads((run / "train.json").read_text()) if (run / "train.json").exists() else {}
    wall = _train_wall_at(run, env_steps)
    return {
        **m,
        "eval_env_steps": m["env_steps"],
        "source": "omnisafe",
        "algo": train.get("algo"),
        "seed": train.get("seed"),
        "env_steps": env_steps,  # the training budget of this policy
        "run_env_steps": train.get("env_steps"),
        "epoch": epoch,
        "train_wall_s": wall,
        "wall_s": wall,
    }


def _train_wall_at(run: Path, env_steps: int) -> float | None:
    """OmniSafe's own ``Time/Total`` at that epoch (its ``progress.csv``)."""
    import csv

    with open(run / "progress.csv") as f:
        for row in csv.DictReader(f):
            if int(float(row["TotalEnvSteps"])) == env_steps:
                return round(float(row["Time/Total"]), 1)
    return None


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--run", type=Path, required=True)
    p.add_argument("--final-at", type=int, nargs="*", default=[300_000, 1_000_000])
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--curve-every", type=int, default=100_000)
    p.add_argument("--curve-episodes", type=int, default=3)
    a = p.parse_args(argv)
    torch.set_num_threads(1)
    done = max(saved_epochs(a.run)) * steps_per_epoch(a.run)
    for steps in a.final_at:
        if steps > done:
            print(f"skip {steps}: the run saved policies up to {done} env steps")
            continue
        res = {**evaluate_at(a.run, steps, a.episodes), "provenance": provenance()}
        (a.run / f"result_{steps}.json").write_text(json.dumps(res, indent=2) + "\n")
        print(steps, {k: res[k] for k in ("return_mean", "cost_mean", "cost_violation_rate")})
    if a.curve_every:
        rows = []
        for steps in range(a.curve_every, done + 1, a.curve_every):
            m = evaluate_at(a.run, steps, a.curve_episodes)
            rows.append({k: m[k] for k in ("env_steps", "return_mean", "cost_mean", "episodes")})
            rows[-1]["wall_s"] = m["train_wall_s"]
        text = "".join(json.dumps(r) + "\n" for r in rows)
        (a.run / "curve.jsonl").write_text(text)


if __name__ == "__main__":
    main()
