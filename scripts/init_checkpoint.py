"""Write an untrained SAMIL checkpoint whose encoder statistics are fitted on random rollouts.

Usage: python scripts/init_checkpoint.py OUT_DIR [--episodes 2] [--seed 0]
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from samil_core.agent import SamilAgent
from samil_core.checkpoint import Manifest
from samil_core.envs import make_env, random_policy, run_episode


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("out")
    p.add_argument("--episodes", type=int, default=2)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    env = make_env()
    eps = [run_episode(env, random_policy(rng), seed=args.seed + i) for i in range(args.episodes)]
    obs = torch.from_numpy(np.concatenate([e.obs for e in eps]))
    agent = SamilAgent()
    agent.encoder.fit(obs)
    agent.joint.obs_mean.data.copy_(agent.encoder.standardizer.mean)
    agent.joint.obs_std.data.copy_(agent.encoder.standardizer.std)
    steps = sum(e.env_steps for e in eps)
    agent.save(
        args.out,
        Manifest(
            name="samil-untrained",
            seed=args.seed,
            env_steps=steps,
            command=f"python scripts/init_checkpoint.py {args.out} --episodes {args.episodes}",
            notes="untrained weights; encoder statistics from uniform-random rollouts",
        ),
    )
    print(f"wrote {args.out} ({steps} env steps)")


if __name__ == "__main__":
    main()
