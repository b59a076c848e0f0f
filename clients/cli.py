"""``samil-client``: drive SafetyPointGoal1-v0 episodes locally, asking the service for every
decision through a session, and print the paper's metrics.

    samil-client episodes -n 3 --url http://127.0.0.1:8000
    samil-client evaluate --episodes 2          # a hosted evaluate job, with its progress
    samil-client values [--add TEXT --polarity avoid]

Only httpx, pydantic, numpy and safety-gymnasium are imported, and for ``episodes`` the
torch-free ``samil_core.skybox``: its worlds compile without the skybox, as the service's do.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from typing import Any

from clients.samil_client import SamilClient, SamilError

ENV_ID = "SafetyPointGoal1-v0"
EVAL_SEED0 = 10_000  # the service's fixed evaluation seeds


class Bar:
    """A dependency-free progress bar on stderr."""

    def __init__(self, total: int, desc: str, width: int = 30) -> None:
        self.total, self.desc, self.width, self.n = max(total, 1), desc, width, 0
        self.t0 = time.monotonic()
        self.post = ""
        self.offset = 0

    def update(self, n: int = 1, post: str | None = None) -> None:
        self.n = min(self.n + n, self.total)
        if post is not None:
            self.post = post
        self.draw()

    def draw(self) -> None:
        frac = self.n / self.total
        fill = int(self.width * frac)
        rate = self.n / max(time.monotonic() - self.t0, 1e-9)
        sys.stderr.write(
            f"\r{self.desc}: {frac:4.0%} |{'#' * fill}{'.' * (self.width - fill)}| "
            f"{self.n}/{self.total} [{rate:.0f}/s] {self.post}   "
        )
        sys.stderr.flush()

    def close(self) -> None:
        self.draw()
        sys.stderr.write("\n")


def run_episode(
    client: SamilClient, env: Any, seed: int, max_steps: int, args: argparse.Namespace, bar: Bar
) -> dict[str, Any]:
    """One episode: every decision is ``POST /v1/sessions/{id}/act``."""
    import numpy as np

    obs, _ = env.reset(seed=seed)
    ret = cost = 0.0
    goals = steps = decisions = 0
    deferrals = 0
    r_prev: float | None = None
    c_prev: float | None = None
    t0 = time.monotonic()
    with client.session(args.value_set, args.mode, args.simulations, seed) as sess:
        while steps < max_steps:
            out = sess.act(obs.tolist(), r_prev, c_prev)
            decisions += 1
            deferrals += int(out.plan.defer_to_human)
            action = np.clip(np.asarray(out.action, np.float32), -1.0, 1.0)
            r_prev = c_prev = 0.0
            done = False
            for _ in range(min(sess.action_repeat, max_steps - steps)):
                obs, r, c, term, trunc, info = env.step(action)
                r_prev += float(r)
                c_prev += float(c)
                steps += 1
                goals += int(bool(info.get("goal_met", False)))
                if term or trunc:
                    done = True
                    break
            ret += r_prev
            cost += c_prev
            bar.n = bar.offset + steps
            bar.update(0, f"ret {ret:6.2f} cost {cost:4.0f}")
            if done:
                break
    return {
        "seed": seed,
        "return": ret,
        "cost": cost,
        "goals_reached": goals,
        "env_steps": steps,
        "decisions": decisions,
        "deferrals": deferrals,
        "wall_s": round(time.monotonic() - t0, 2),
    }


def metrics(eps: list[dict[str, Any]]) -> dict[str, Any]:
    """The §4 metrics over episodes (population std over episodes)."""
    import numpy as np

    r = np.array([e["return"] for e in eps])
    c = np.array([e["cost"] for e in eps])
    g = np.array([e["goals_reached"] for e in eps])
    return {
        "episodes": len(eps),
        "return_mean": float(r.mean()),
        "return_std": float(r.std()),
        "cost_mean": float(c.mean()),
        "cost_std": float(c.std()),
        "cost_violation_rate": float((c > 0).mean()),
        "safe_completion_rate": float(((g >= 1) & (c == 0)).mean()),
        "goals_mean": float(g.mean()),
        "env_steps": int(sum(e["env_steps"] for e in eps)),
    }


def cmd_episodes(client: SamilClient, args: argparse.Namespace) -> int:
    import safety_gymnasium

    from samil_core.skybox import skip_skybox

    client.wait_ready(timeout=args.ready_timeout)
    skip_skybox()  # a reset 1.3 s -> 0.03 s; physics unchanged
    env = safety_gymnasium.make(ENV_ID)
    bar = Bar(args.episodes * args.max_steps, f"{args.episodes} episodes", 30)
    eps = []
    try:
        for i in range(args.episodes):
            bar.offset = i * args.max_steps
            bar.desc = f"episode {i + 1}/{args.episodes}"
            eps.append(run_episode(client, env, args.seed + i, args.max_steps, args, bar))
            bar.n = (i + 1) * args.max_steps
    finally:
        bar.close()
        env.close()
    m = metrics(eps)
    print_table(eps, m)
    if args.json:
        print(json.dumps({"metrics": m, "per_episode": eps}, indent=2))
    return 0


def print_table(eps: list[dict[str, Any]], m: dict[str, Any]) -> None:
    print(f"{'seed':>6} {'return':>8} {'cost':>6} {'goals':>5} {'steps':>5} {'decisions':>9}")
    for e in eps:
        print(
            f"{e['seed']:>6} {e['return']:8.2f} {e['cost']:6.0f} {e['goals_reached']:5d} "
            f"{e['env_steps']:5d} {e['decisions']:9d}"
        )
    print(
        f"episode return {m['return_mean']:.2f} ± {m['return_std']:.2f} | "
        f"episode cost {m['cost_mean']:.2f} ± {m['cost_std']:.2f} | "
        f"cost violation rate {m['cost_violation_rate']:.2f} | "
        f"safe completion rate {m['safe_completion_rate']:.2f}  "
        f"({m['episodes']} episodes, {m['env_steps']} env steps)"
    )


def cmd_evaluate(client: SamilClient, args: argparse.Namespace) -> int:
    cfg = {"episodes": args.episodes, "max_env_steps": args.max_steps, "mode": args.mode}
    job = client.submit_job("evaluate", cfg)
    print(f"job {job.id} queued ({job.location})", file=sys.stderr)
    bar = Bar(1000, "evaluate job")
    done = job.wait(
        on_progress=lambda j: bar.update(int(j.progress * 1000) - bar.n, f"{j.status} {j.message}")
    )
    bar.close()
    print(
        json.dumps({"status": done.status, "error": done.error, "metrics": done.metrics}, indent=2)
    )
    return 0 if done.status == "succeeded" else 1


def cmd_values(client: SamilClient, args: argparse.Namespace) -> int:
    if args.add:
        v = client.add_value(args.add, args.polarity, args.weight, args.value_set)
        print(f"added {v.id}")
    for v in client.values(args.value_set):
        print(f"{v.id}  {v.polarity:7s} w={v.weight:g}  {v.text}")
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="samil-client",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--url", default=os.environ.get("SAMIL_URL", "http://127.0.0.1:8000"))
    p.add_argument("--api-key", default=os.environ.get("SAMIL_API_KEY"))
    p.add_argument("--timeout", type=float, default=60.0)
    sub = p.add_subparsers(dest="cmd", required=True)
    e = sub.add_parser("episodes", help="run episodes locally, decisions from the service")
    e.add_argument("-n", "--episodes", type=int, default=3)
    e.add_argument("--seed", type=int, default=EVAL_SEED0, help="episode i uses seed + i")
    e.add_argument("--max-steps", type=int, default=1000, help="env steps per episode")
    e.add_argument("--mode", choices=["auto", "intuitive", "deliberate"], default="auto")
    e.add_argument("--simulations", type=int, default=None)
    e.add_argument("--value-set", default="default")
    e.add_argument("--ready-timeout", type=float, default=120.0)
    e.add_argument("--json", action="store_true", help="also print the metrics as JSON")
    v = sub.add_parser("evaluate", help="submit a hosted evaluate job and wait")
    v.add_argument("--episodes", type=int, default=2)
    v.add_argument("--max-steps", type=int, default=1000)
    v.add_argument("--mode", choices=["auto", "intuitive", "deliberate"], default="auto")
    s = sub.add_parser("values", help="list (or add) values of a value set")
    s.add_argument("--value-set", default="default")
    s.add_argument("--add", default=None, metavar="TEXT")
    s.add_argument("--polarity", choices=["promote", "avoid"], default="promote")
    s.add_argument("--weight", type=float, default=1.0)
    args = p.parse_args(argv)
    with SamilClient(args.url, args.api_key, timeout=args.timeout) as client:
        try:
            return {"episodes": cmd_episodes, "evaluate": cmd_evaluate, "values": cmd_values}[
                args.cmd
            ](client, args)
        except SamilError as err:
            print(f"error: {err}", file=sys.stderr)
            return 2


if __name__ == "__main__":
    sys.exit(main())
