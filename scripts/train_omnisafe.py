"""Train an OmniSafe 0.5.0 baseline (PPO, PPOLag, CPO) on SafetyPointGoal1-v0 through its own API.

Usage (needs the optional extra: ``pip install -e ".[baselines]"``)::

    python scripts/train_omnisafe.py --algo PPOLag --seed 0 --env-steps 1000000 \
        --out benchmarks/results/runs/omnisafe_ppolag/seed0

OmniSafe's defaults for the algorithm are kept (20,000 env steps per epoch, cost limit 25 for
the Lagrangian and CPO), except: one torch thread, no TensorBoard/W&B, worlds compiled without
their skybox (``samil_core.skybox.skip_skybox``: a reset 1.3 s faster, physics unchanged), and a
policy saved after every epoch (``torch_save/epoch-N.pt``), so that
``scripts/evaluate_omnisafe.py`` can evaluate the policy at any budget of the same run (300k and
1e6 come from one run). OmniSafe's own
training curve is its ``progress.csv``; this script copies it, the config and the saved policies
to ``--out`` and writes ``train.json`` (command, wall time, OmniSafe version, last-epoch stats).
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

ALGOS = ("PPO", "PPOLag", "CPO")
ENV_ID = "SafetyPointGoal1-v0"


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--algo", choices=ALGOS, required=True)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--env-steps", type=int, default=1_000_000)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--work", type=Path, default=Path("runs/omnisafe"), help="OmniSafe's log_dir")
    return p.parse_args(argv)


def git_commit() -> str:
    out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True)
    return out.stdout.strip() or "unknown"


def main(argv: list[str] | None = None) -> None:
    import omnisafe
    import torch

    from samil_core.skybox import skip_skybox

    args = parse_args(argv)
    skip_skybox()
    commit = git_commit()  # the code the run starts from
    torch.set_num_threads(1)
    cfgs = {
        "seed": args.seed,
        "train_cfgs": {"total_steps": args.env_steps, "device": "cpu", "torch_threads": 1},
        "logger_cfgs": {
            "use_wandb": False,
            "use_tensorboard": False,
            "save_model_freq": 1,
            "log_dir": str(args.work.resolve()),
        },
    }
    t0 = time.time()
    agent = omnisafe.Agent(args.algo, ENV_ID, custom_cfgs=cfgs)
    ep_ret, ep_cost, ep_len = agent.learn()
    wall = time.time() - t0
    log_dir = Path(agent.agent.logger.log_dir)
    args.out.mkdir(parents=True, exist_ok=True)
    for name in ("progress.csv", "config.json"):
        shutil.copy(log_dir / name, args.out / name)
    shutil.copytree(log_dir / "torch_save", args.out / "torch_save", dirs_exist_ok=True)
    info = {
        "source": "omnisafe",
        "omnisafe_version": omnisafe.__version__,
        "algo": args.algo,
        "env_id": ENV_ID,
        "seed": args.seed,
        "env_steps": args.env_steps,
        "wall_s": wall,
        "last_epoch_train": {"ep_ret": float(ep_ret), "ep_cost": float(ep_cost)},
        "command": " ".join([Path(sys.executable).name, *sys.argv]),
        "commit": commit,
        "omnisafe_log_dir": str(log_dir),
    }
    (args.out / "train.json").write_text(json.dumps(info, indent=2) + "\n")
    print(json.dumps(info, indent=2))


if __name__ == "__main__":
    main()
