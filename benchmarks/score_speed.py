"""Time eq. 2 scoring of 10,000 observations against the 5-value default set (one thread).

Usage: python benchmarks/score_speed.py  -> prints median / min / p90 ms over 20 repeats.
"""

from __future__ import annotations

import json
import time

import numpy as np
import torch

from samil_core.envs import make_env, random_policy, run_episode
from samil_core.joint_training import default_scorer


def main() -> None:
    torch.set_num_threads(1)
    scorer = default_scorer()
    env = make_env()
    obs = np.concatenate(
        [run_episode(env, random_policy(np.random.default_rng(i)), seed=i).obs for i in range(10)]
    )[:10_000]
    times = []
    for _ in range(23):
        t0 = time.perf_counter()
        scorer(obs)
        times.append((time.perf_counter() - t0) * 1000)
    ms = np.asarray(times[3:])
    out = {
        "observations": len(obs),
        "values": len(scorer.values),
        "median_ms": round(float(np.median(ms)), 2),
        "min_ms": round(float(ms.min()), 2),
        "p90_ms": round(float(np.percentile(ms, 90)), 2),
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
