"""A short demo episode of the SAMIL agent on SafetyPointGoal1-v0."""

from __future__ import annotations

import argparse

import numpy as np
import torch
from tqdm import tqdm

from samil_core.agent import ActingMemory, SamilAgent
from samil_core.envs import make_env, run_episode


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--checkpoint", default=None, help="checkpoint directory (default: untrained)")
    p.add_argument("--steps", type=int, default=200, help="env steps")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    agent = SamilAgent.load(args.checkpoint)[0] if args.checkpoint else SamilAgent()
    memory = [ActingMemory(seed=args.seed)]

    def policy(obs: np.ndarray) -> np.ndarray:
        action, _, memory[0] = agent.act(obs, memory[0])
        return action

    env = make_env()
    with tqdm(total=args.steps, desc="demo episode", unit="step") as bar:
        ep = run_episode(
            env,
            policy,
            seed=args.seed,
            action_repeat=agent.cfg.action_repeat,
            max_env_steps=args.steps,
            on_step=bar.update,
        )
    print(f"env steps {ep.env_steps}  return {ep.ret:.2f}  cost {ep.cost:.0f}")


if __name__ == "__main__":
    main()
