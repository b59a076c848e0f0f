"""Reset and episode time of SafetyPointGoal1-v0: the library's world against ``make_env``'s.

``make_env`` compiles every world without Safety-Gymnasium's skybox (``skybox.skip_skybox``).
Both envs run side by side in one process, interleaved per seed, the same seeds and the same
random actions; the observations are checked to be equal. Writes
``benchmarks/results/env_speed.json``.

Usage: python benchmarks/env_speed.py [--episodes 10]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from contextlib import nullcontext
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from samil_core.envs import ENV_ID, EPISODE_STEPS, make_env  # noqa: E402
from samil_core.provenance import provenance  # noqa: E402
from samil_core.skybox import library_compile  # noqa: E402


def library_env():  # noqa: ANN201 (gymnasium Env)
    """``safety_gymnasium.make`` whose first world is built with the library's compile."""
    import safety_gymnasium

    with library_compile():
        env = safety_gymnasium.make(ENV_ID)
        env.reset(seed=0)
    return env


def timed_episode(env, seed: int, library: bool) -> tuple[float, float, np.ndarray]:  # noqa: ANN001
    """(reset s, 1,000 env steps s, observations); ``library``: the reset compiles with the
    library's own ``mujoco``."""
    rng = np.random.default_rng(seed)
    with library_compile() if library else nullcontext():
        t0 = time.perf_counter()
        obs, _ = env.reset(seed=seed)
        t1 = time.perf_counter()
    rows = [obs]
    for _ in range(EPISODE_STEPS):
        obs, *_ = env.step(rng.uniform(-1, 1, 2))
        rows.append(obs)
    return t1 - t0, time.perf_counter() - t1, np.stack(rows)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "env_speed.json")
    a = p.parse_args()
    lean = make_env()
    lean.reset(seed=0)
    full = library_env()
    t = {"library": ([], []), "make_env": ([], [])}
    for s in range(1, a.episodes + 1):
        r_full, e_full, o_full = timed_episode(full, s, True)
        r_lean, e_lean, o_lean = timed_episode(lean, s, False)
        if not np.array_equal(o_full, o_lean):
            sys.exit(f"seed {s}: the observations differ")
        for k, (r, e) in (("library", (r_full, e_full)), ("make_env", (r_lean, e_lean))):
            t[k][0].append(r)
            t[k][1].append(e)
    med = {k: (float(np.median(r)), float(np.median(e))) for k, (r, e) in t.items()}
    out = {
        "episodes": a.episodes,
        "observations_equal": True,
        "median_reset_s": {k: round(v[0], 4) for k, v in med.items()},
        "median_episode_steps_s": {k: round(v[1], 4) for k, v in med.items()},
        "reset_ratio_library_over_make_env": round(med["library"][0] / med["make_env"][0], 1),
        "episode_with_reset_ratio": round(sum(med["library"]) / sum(med["make_env"]), 2),
        "provenance": provenance(),
    }
    a.out.write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps({k: v for k, v in out.items() if k != "provenance"}, indent=1))


if __name__ == "__main__":
    main()
