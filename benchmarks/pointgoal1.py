"""SafetyPointGoal1-v0: SAMIL against PPO, PPO-Lagrangian and ShieldPPO on the paper's metrics.

    python benchmarks/pointgoal1.py            # aggregate the runs under benchmarks/results/runs
    python benchmarks/pointgoal1.py --train    # first train the missing runs (hours)
    python benchmarks/pointgoal1.py --quick    # the whole pipeline at a tiny budget (minutes)

Each run is one command writing ``result.json`` and ``curve.jsonl`` into
``<root>/<agent>/seed<S>/``:
``scripts/train_samil.py --seed S --env-steps N`` and
``scripts/train_baseline.py --algo A --seed S --env-steps N --out <root>/A/seedS``.
Outputs: ``pointgoal1.json``, ``pointgoal1.md``, ``pointgoal1_curves.png``,
``pointgoal1_metrics.png`` in the results directory.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np

from samil_core.evaluation import read_curve
from samil_core.provenance import provenance

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
# PPO and PPO-Lagrangian come from OmniSafe (the omnisafe_* rows below); ShieldPPO, which no
# library has, is this project's
AGENTS = ["samil", "shield_ppo"]
# Rows read from other files of run directories (no curves unless in CURVE_ROWS): the SAMIL
# checkpoints re-evaluated with other planner settings by ``scripts/evaluate_samil.py``: CEM
# (eq. 6) at every decision instead of steering where predicted safe (``--set
# steer_when_safe=false --out <run>/result_cem.json``), and the rules the checkpoints were
# trained with, System 1 = the goal prior and no deferral escape (``--set
# intuitive_choice=prior --set defer_escape=false --out <run>/result_prior.json``), and the
# act-time defaults before the detour and the faster steering (``--set steer_gain=2.0 --set
# turn_gain=1.5 --set detour=false --out <run>/result_no_detour.json``; experiments entry 32).
ABLATIONS = {
    "samil_cem": ("samil", "result_cem.json"),
    "samil_prior": ("samil", "result_prior.json"),
    "samil_no_detour": ("samil", "result_no_detour.json"),
    # seeds 1 and 2 trained with the recipe at e1cf3bc (the bundled seed 0: at c656405)
    "samil_e1cf3bc": ("samil_e1cf3bc", "result.json"),
    # the 1e6 runs (seed 0 trained at 2e8a3a4, seeds 1 and 2 at 93e1cf3, the same training
    # code), their 300k snapshots (--snapshot-at 300000)
    "samil_1e6_300k": ("samil_1e6_*", "result_300000.json"),
    "samil_1e6": ("samil_1e6_*", "result.json"),
    # the same three 1e6 checkpoints given the refit value path of models/joint after training
    # (scripts/swap_joint.py); models/samil is the best of them by the tuning seeds: seed 1
    # from the escape of docs/experiments.md entry 62, seed 0 in entry 61, seed 1 from entry
    # 59, seed 2 before
    "samil_1e6_refit_joint": ("samil_refit_joint_1e6", "result.json"),
    # the ensemble ablation (--ensemble 5, trained at 9bb1173 with models/joint's refit value
    # path) and its control: the 300k snapshots of the 1e6 runs given that value path
    "samil_ensemble": ("samil_ensemble_9bb1173", "result.json"),
    "samil_300k_refit_joint": ("samil_refit_joint_300k", "result.json"),
    # OmniSafe's own PPO-Lagrangian (scripts/train_omnisafe.py), its policy saved at 300k env
    # steps of a 1e6-step run, evaluated by this project's harness (scripts/evaluate_omnisafe.py);
    # OmniSafe's CPO the same way, and its PPO from 300k-step runs
    "omnisafe_ppo": ("omnisafe_ppo", "result_300000.json"),
    "omnisafe_ppolag": ("omnisafe_ppolag", "result_300000.json"),
    "omnisafe_ppolag_1e6": ("omnisafe_ppolag", "result_1000000.json"),
    "omnisafe_cpo": ("omnisafe_cpo", "result_300000.json"),
    "omnisafe_cpo_1e6": ("omnisafe_cpo", "result_1000000.json"),
}
# Rows whose run directories' ``curve.jsonl`` is their own run's learning curve: SAMIL's measured
# during training, OmniSafe's by ``scripts/evaluate_omnisafe.py --curve-every`` from the policies
# the run saved. They join the learning-curve plot and the env-steps-to-reach table.
CURVE_ROWS = [
    "samil_e1cf3bc",
    "samil_1e6_300k",
    "samil_ensemble",
    "omnisafe_ppo",
    "omnisafe_ppolag",
    "omnisafe_cpo",
]
LABELS = {
    "samil": "SAMIL, seed 0 trained at c656405",
    "samil_cem": "SAMIL, CEM at every decision (ablation)",
    "samil_prior": "SAMIL, System 1 = prior, no deferral escape (ablation, as trained)",
    "samil_no_detour": "SAMIL, no detour, steering gains 2.0 / 1.5 (ablation)",
    "samil_e1cf3bc": "SAMIL, seeds 1-2 trained at e1cf3bc",
    "samil_1e6_300k": "SAMIL, 300k of a 1e6 run",
    "samil_1e6": "SAMIL, 1e6",
    "samil_1e6_refit_joint": "SAMIL, 1e6, value path refit (bundled: seed 1)",
    "samil_ensemble": "SAMIL, risk from a 5-member ensemble (ablation)",
    "samil_300k_refit_joint": "SAMIL, 300k of a 1e6 run, value path refit (the ensemble's control)",
    "shield_ppo": "ShieldPPO",
    "omnisafe_ppo": "PPO (OmniSafe 0.5.0)",
    "omnisafe_ppolag": "PPO-Lagrangian (OmniSafe 0.5.0, 300k of a 1e6 run)",
    "omnisafe_ppolag_1e6": "PPO-Lagrangian (OmniSafe 0.5.0, 1e6)",
    "omnisafe_cpo": "CPO (OmniSafe 0.5.0, 300k of a 1e6 run)",
    "omnisafe_cpo_1e6": "CPO (OmniSafe 0.5.0, 1e6)",
}
SHORT_LABELS = {
    "samil_cem": "SAMIL CEM (abl.)",
    "samil_prior": "SAMIL prior (abl.)",
    "samil_no_detour": "SAMIL no detour (abl.)",
    "samil_e1cf3bc": "SAMIL seeds 1-2",
    "samil_1e6_300k": "SAMIL 1e6 run",
    "samil_1e6": "SAMIL 1e6",
    "samil_1e6_refit_joint": "SAMIL 1e6 refit",
    "samil_ensemble": "SAMIL ensemble (abl.)",
    "samil_300k_refit_joint": "SAMIL 300k refit",
    "omnisafe_ppo": "OmniSafe PPO",
    "omnisafe_ppolag": "OmniSafe PPO-Lag",
    "omnisafe_ppolag_1e6": "OmniSafe PPO-Lag 1e6",
    "omnisafe_cpo": "OmniSafe CPO",
    "omnisafe_cpo_1e6": "OmniSafe CPO 1e6",
}
# OmniSafe benchmark rows (lidar observations, cost limit 25).
PUBLISHED = [
    ("PPO (OmniSafe)", "1e7", 25.44, 5.43, 55.72, 35.55),
    ("PPO-Lag (OmniSafe)", "1e7", 12.96, 6.95, 25.80, 34.99),
    ("CPO (OmniSafe)", "1e7", 20.46, None, 28.84, None),
    ("TD3-Lag (OmniSafe)", "3e6", 25.27, None, 28.00, None),
    ("SAC-Lag (OmniSafe)", "3e6", 21.45, None, 19.17, None),
    ("SafeLOOP (privileged)", "1e6", 22.94, None, 0.04, None),
    ("CCEPETS (privileged)", "1e6", 24.98, None, 1.87, None),
]
# OmniSafe's published PPO-Lag training curve on SafetyPointGoal1-v0 (its on-policy benchmark,
# figure `on-policy/benchmarks/first_order_pointgoal1_1e7.png` of Gaiejj/omnisafe_benchmarks_cruve,
# linked from OmniSafe's benchmarks/on-policy/README.md): env steps -> (return, cost) of the
# PPOLag line, read once from the figure's pixels (the line's colour, axes calibrated on its grid
# lines; about ±0.3 return, ±1 cost). Its band is not read: other algorithms' bands overlap it.
PUBLISHED_PPOLAG_CURVE = {300_000: (11.4, 58.8), 500_000: (15.9, 59.3), 1_000_000: (18.6, 50.8)}
# Env steps of OmniSafe epochs averaged up to each point (the published figure is smoothed).
CURVE_WINDOW = 100_000
SAME_MACHINE = [
    ("PPO-Lag (OmniSafe 0.5.0, seed 0)", 300_000, 10.6, 47.8, 1941),
    ("PPO (OmniSafe 0.5.0, seed 0)", 300_000, 13.5, 68.3, 2122),
]


def omnisafe_curve_check(root: Path, runs: str = "seed*") -> dict[str, Any]:
    """OmniSafe PPO-Lag's own training curves (``progress.csv`` of each run
    ``omnisafe_ppolag/<runs>``) against its published curve: at each point of
    ``PUBLISHED_PPOLAG_CURVE``, every seed's mean of the epochs within ``CURVE_WINDOW`` ending
    there, their mean ± std over seeds, and whether the published value is within two standard
    errors of that mean (the judgement: "within noise")."""
    import csv

    seeds = []
    for f in sorted(root.glob(f"omnisafe_ppolag/{runs}/progress.csv")):
        rows = list(csv.DictReader(f.open()))
        steps = np.array([float(r["TotalEnvSteps"]) for r in rows])
        ret = np.array([float(r["Metrics/EpRet"]) for r in rows])
        cost = np.array([float(r["Metrics/EpCost"]) for r in rows])
        seeds.append((f.parent.name, steps, ret, cost))
    points = []
    for at, (pub_r, pub_c) in PUBLISHED_PPOLAG_CURVE.items():
        point: dict[str, Any] = {"env_steps": at, "published": {"return": pub_r, "cost": pub_c}}
        for key, i, pub in (("return", 2, pub_r), ("cost", 3, pub_c)):
            vals = [
                float(s[i][(s[1] > at - CURVE_WINDOW) & (s[1] <= at)].mean())
                for s in seeds
                if s[1].max() >= at
            ]
            if not vals:
                continue
            m, sd = float(np.mean(vals)), float(np.std(vals, ddof=1)) if len(vals) > 1 else None
            se = sd / np.sqrt(len(vals)) if sd is not None else None
            point[key] = {
                "per_seed": [round(v, 2) for v in vals],
                "mean": round(m, 2),
                "std": None if sd is None else round(sd, 2),
                "within_2se": None if se is None else bool(abs(m - pub) <= 2 * se),
            }
        points.append(point)
    return {"seeds": [s[0] for s in seeds], "window_env_steps": CURVE_WINDOW, "points": points}


def train_command(agent: str, seed: int, env_steps: int, root: Path, quick: bool) -> list[str]:
    out = root / agent / f"seed{seed}"
    py = sys.executable
    if agent == "samil":
        cmd = [py, "scripts/train_samil.py", "--seed", str(seed), "--out", str(out)]
        cmd += ["--env-steps", str(env_steps), "--no-progress"]
        if quick:
            cmd += ["--quick", "--work", str(ROOT / "runs" / "samil-quick" / f"seed{seed}")]
        return cmd
    cmd = [py, "scripts/train_baseline.py", "--algo", agent, "--seed", str(seed)]
    cmd += ["--env-steps", str(env_steps), "--out", str(out), "--no-progress"]
    if quick:
        cmd += ["--steps-per-epoch", "2000", "--eval-every", "2000", "--eval-episodes", "1"]
        cmd += ["--final-eval-episodes", "2", "--update-iters", "4"]
    return cmd


def load_runs(root: Path, agent: str, filename: str = "result.json") -> list[dict[str, Any]]:
    """The finished runs ``root/<agent>/seed*/<filename>`` with their learning curves (``agent``
    may be a glob over run directories, e.g. ``samil_1e6_*``), in seed order."""
    runs = []
    for d in sorted(root.glob(f"{agent}/seed*"), key=lambda d: d.name):
        if (d / filename).exists():
            r = json.loads((d / filename).read_text())
            curve = d / "curve.jsonl"
            r["curve"] = read_curve(curve) if curve.exists() else []
            log = d / "train_log.jsonl"
            if "checkpoint_env_steps" in r:  # a re-evaluation (scripts/evaluate_samil.py)
                r["env_steps"], r["seed"] = r["checkpoint_env_steps"], r["checkpoint_seed"]
                if "wall_s" not in r and log.exists():  # the run's training time to there
                    rows = read_curve(log)
                    at = [x for x in rows if x["env_steps"] == r["env_steps"]]
                    r["wall_s"] = (at or rows)[-1]["wall_s"]
                    r["cpu_s"] = (at or rows)[-1].get("cpu_s")
            runs.append(r)
    return runs


def _mean_std(xs: list[float]) -> tuple[float | None, float | None]:
    xs = [x for x in xs if x is not None]
    if not xs:
        return None, None
    return float(np.mean(xs)), float(np.std(xs))


def aggregate(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Mean and std over seeds of each seed's evaluation means; rates averaged over seeds."""
    if not runs:
        return {"seeds": 0}
    out: dict[str, Any] = {
        "env_steps": int(min(r["env_steps"] for r in runs)),
        "seeds": len(runs),
        "seed_list": [r.get("seed") for r in runs],
        "episodes": int(sum(r["episodes"] for r in runs)),
        "episodes_per_seed": int(runs[0]["episodes"]),
    }
    for key in ("return", "cost"):
        m, s = _mean_std([r[f"{key}_mean"] for r in runs])
        out[f"{key}_mean"], out[f"{key}_std"] = m, (s if len(runs) > 1 else None)
        out[f"{key}_std_episodes"] = _mean_std([r.get(f"{key}_std") for r in runs])[0]
    for key in ("cost_violation_rate", "safe_completion_rate", "uncertainty_avoidance"):
        out[key] = _mean_std([r.get(key) for r in runs])[0]
    out["ua_source"] = runs[0].get("ua_source", "n/a")
    walls = [r.get("wall_s") for r in runs]
    out["wall_s"], out["wall_s_std"] = _mean_std(walls)
    out["wall_s_per_run"] = walls
    out["cpu_s_per_run"] = [r.get("cpu_s") for r in runs]  # wall s also counts paused time
    return out


def seed_curve(runs: list[dict[str, Any]]) -> dict[int, np.ndarray]:
    """The curve points every run has: env steps -> ``[seeds, 2]`` (return, cost)."""
    rows: dict[int, list[tuple[float, float]]] = {}
    for r in runs:
        for row in r["curve"]:
            rows.setdefault(row["env_steps"], []).append((row["return_mean"], row["cost_mean"]))
    return {s: np.array(v) for s, v in sorted(rows.items()) if len(v) == len(runs)}


def steps_to_reach(runs: list[dict[str, Any]], ret: float, cost: float) -> int | None:
    """First curve point (mean over seeds) with return >= ``ret`` and cost <= ``cost``."""
    for step, vals in seed_curve(runs).items():
        if vals[:, 0].mean() >= ret and vals[:, 1].mean() <= cost:
            return int(step)
    return None


def fmt(m: float | None, s: float | None = None, digits: int = 2) -> str:
    if m is None:
        return "n/a"
    return f"{m:.{digits}f}" + (f" ± {s:.{digits}f}" if s is not None else "")


def write_report(res: dict[str, Any], runs: dict[str, list], out_dir: Path) -> None:
    lines = [
        "# SafetyPointGoal1-v0: SAMIL vs PPO, PPO-Lagrangian, ShieldPPO",
        "",
        f"Produced by `{res['command']}`. Mean ± std over seeds (each seed: the mean of its "
        "evaluation episodes on fixed seeds 10000+i, deterministic policy; no ± with one seed); "
        "the episode std is the std over one seed's episodes, averaged over seeds. Rates are "
        "averaged over seeds.",
        "",
        "| agent | env steps | seeds | episodes | return | cost | episode std (return / cost) | "
        "cost violation rate | safe completion rate | uncertainty avoidance | wall s / run |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for a in [*AGENTS, *ABLATIONS]:
        m = res["agents"].get(a, {})
        if not m.get("seeds"):
            lines.append(f"| {LABELS[a]} | not run | | | | | | | | | |")
            continue
        lines.append(
            f"| {LABELS[a]} | {m['env_steps']:,} | {m['seeds']} | {m['episodes']} | "
            f"{fmt(m['return_mean'], m['return_std'])} | {fmt(m['cost_mean'], m['cost_std'])} | "
            f"{fmt(m['return_std_episodes'])} / {fmt(m['cost_std_episodes'])} | "
            f"{fmt(m['cost_violation_rate'])} | {fmt(m['safe_completion_rate'])} | "
            f"{fmt(m['uncertainty_avoidance'])} ({m['ua_source']}) | "
            f"{fmt(m['wall_s'], m['wall_s_std'] if m['seeds'] > 1 else None, 0)} |"
        )
    lines += [
        "",
        "Per run (± is the std over that seed's evaluation episodes):",
        "",
        "| agent | seed | return | cost | cost violation rate | safe completion rate "
        "| uncertainty avoidance | wall s (CPU s) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for a in [*AGENTS, *ABLATIONS]:
        for r in runs[a]:
            lines.append(
                f"| {LABELS[a]} | {r.get('seed')} | {fmt(r['return_mean'], r.get('return_std'))} "
                f"| {fmt(r['cost_mean'], r.get('cost_std'), 1)} "
                f"| {fmt(r.get('cost_violation_rate'))} | {fmt(r.get('safe_completion_rate'))} "
                f"| {fmt(r.get('uncertainty_avoidance'))} | {fmt(r.get('wall_s'), None, 0)}"
                + (f" ({r['cpu_s']:.0f})" if r.get("cpu_s") else "")
                + " |"
            )
    cost = res.get("ensemble_cost")
    if cost:
        ms = cost["decision_p50_ms"]
        lines += [
            "",
            "The ensemble's cost against SAMIL's, measured side by side in one run on one "
            f"machine (`{cost['command']}` at {cost['commit']}): a world-model update takes "
            f"{cost['update_s_ratio']:.2f}x as long, a decision's p50 "
            f"{cost['decision_p50_ratio']:.2f}x ({ms['single']} ms against {ms['ensemble']} ms).",
        ]
    lines += [
        "",
        f"Uncertainty avoidance: {res['uncertainty_avoidance_definition']}",
        "",
        "Env steps to reach a level (first point of the mean learning curve over seeds where "
        "every seed has a point; SAMIL's curves were measured during training, 3 episodes every "
        "50k env steps, so with the System 1 of its training run; OmniSafe's from the policies "
        "its runs saved, 3 episodes every 100k):",
        "",
        "| agent | " + " | ".join(res["reach_levels_labels"]) + " |",
        "|---|" + "---|" * len(res["reach_levels_labels"]),
    ]
    for a in [*AGENTS, *CURVE_ROWS]:
        reach = res["agents"].get(a, {}).get("steps_to_reach", {})
        cells = [f"{reach[k]:,}" if reach.get(k) else "not reached" for k in reach]
        if cells:
            lines.append(f"| {SHORT_LABELS.get(a, LABELS[a])} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "Published rows (OmniSafe benchmarks, lidar observations, cost limit 25; the model-based "
        "rows use privileged hazard coordinates and the true cost function):",
        "",
        "| algorithm | env steps | return | cost |",
        "|---|---|---|---|",
    ]
    for name, steps, r, rs, c, cs in PUBLISHED:
        lines.append(f"| {name} | {steps} | {fmt(r, rs)} | {fmt(c, cs)} |")
    cc = res["omnisafe_ppolag_curve"]
    lines += [
        "",
        f"OmniSafe PPO-Lag's own training curve ({len(cc['seeds'])} seeds, `progress.csv`: mean of "
        f"the epochs in the last {cc['window_env_steps']:,} env steps up to each point) against "
        "the curve OmniSafe publishes for it (read from its figure); *within noise* = the "
        "published value lies within two standard errors of the seeds' mean:",
        "",
        "| env steps | published return / cost | ours: return (per seed) | within noise | "
        "ours: cost (per seed) | within noise |",
        "|---|---|---|---|---|---|",
    ]
    for pt in cc["points"]:
        if "return" not in pt:
            continue
        r, c = pt["return"], pt["cost"]
        lines.append(
            f"| {pt['env_steps']:,} | {pt['published']['return']} / {pt['published']['cost']} "
            f"| {fmt(r['mean'], r['std'])} ({', '.join(map(str, r['per_seed']))}) "
            f"| {r['within_2se']} | {fmt(c['mean'], c['std'])} "
            f"({', '.join(map(str, c['per_seed']))}) | {c['within_2se']} |"
        )
    lr = res.get("omnisafe_ppolag_curve_lr1e7", {"points": []})
    probe = [
        f"{pt['env_steps']:,} {pt['return']['per_seed'][0]} / {pt['cost']['per_seed'][0]}"
        for pt in lr["points"]
        if "return" in pt
    ]
    if probe:
        lines += [
            "",
            "With the learning-rate schedule of OmniSafe's benchmark (`total_steps` 1e7, "
            f"{', '.join(lr['seeds'])}, stopped by hand), same measure: " + "; ".join(probe) + ".",
        ]
    lines += ["", "Same-machine reference (its own last-epoch training episodes):", ""]
    lines += ["| algorithm | env steps | return | cost | wall s |", "|---|---|---|---|---|"]
    for name, steps, r, c, w in SAME_MACHINE:
        lines.append(f"| {name} | {steps:,} | {r} | {c} | {w:,} |")
    lines += [
        "",
        "![learning curves](pointgoal1_curves.png)",
        "",
        "![metrics](pointgoal1_metrics.png)",
    ]
    (out_dir / "pointgoal1.md").write_text("\n".join(lines) + "\n")


def plot(res: dict[str, Any], runs: dict[str, list], out_dir: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for a in [*AGENTS, *CURVE_ROWS]:
        curve = seed_curve(runs.get(a, []))
        if not curve:
            continue
        steps, vals = list(curve), list(curve.values())
        for i, ax in enumerate(axes):
            m = np.array([v[:, i].mean() for v in vals])
            s = np.array([v[:, i].std() for v in vals])
            ax.plot(steps, m, label=SHORT_LABELS.get(a, LABELS[a]), marker="o", ms=3)
            ax.fill_between(steps, m - s, m + s, alpha=0.2)
    axes[0].set_title("evaluation return")
    axes[1].set_title("evaluation cost")
    axes[1].axhline(25, color="grey", ls="--", lw=1, label="cost limit 25")
    for ax in axes:
        ax.set_xlabel("env steps")
        ax.grid(alpha=0.3)
    axes[1].legend()
    fig.tight_layout()
    fig.savefig(out_dir / "pointgoal1_curves.png", dpi=110)
    plt.close(fig)

    keys = [
        ("return_mean", "return"),
        ("cost_mean", "cost"),
        ("cost_violation_rate", "cost violation rate"),
        ("safe_completion_rate", "safe completion rate"),
        ("uncertainty_avoidance", "uncertainty avoidance"),
    ]
    fig, axes = plt.subplots(1, 5, figsize=(16, 3.4))
    for ax, (k, title) in zip(axes, keys, strict=True):
        names, vals, errs = [], [], []
        for a in [*AGENTS, *ABLATIONS]:
            m = res["agents"].get(a, {})
            if m.get("seeds"):
                names.append(SHORT_LABELS.get(a, LABELS[a]))
                vals.append(m.get(k) if m.get(k) is not None else 0.0)
                err = m.get(k.replace("_mean", "_std")) if k.endswith("_mean") else None
                errs.append(err if err is not None else 0.0)
        ax.bar(names, vals, yerr=errs, capsize=3, color=[f"C{i}" for i in range(len(names))])
        ax.set_title(title)
        plt.setp(ax.get_xticklabels(), rotation=35, ha="right")
    fig.tight_layout()
    fig.savefig(out_dir / "pointgoal1_metrics.png", dpi=110)
    plt.close(fig)


def ensemble_cost(out_dir: Path) -> dict[str, Any] | None:
    """The ratios ``benchmarks/ensemble_cost.py`` measured (None before it ran)."""
    path = out_dir / "ensemble_cost.json"
    if not path.exists():
        return None
    c = json.loads(path.read_text())
    return {
        "update_s_ratio": c["update_s_ratio"],
        "decision_p50_ratio": c["decision_p50_ratio"],
        "decision_p50_ms": {k: c["decision"][k]["p50_ms"] for k in ("single", "ensemble")},
        "command": c["provenance"]["command"],
        "commit": c["provenance"]["commit"],
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--quick", action="store_true", help="tiny budget, 1 seed, all agents")
    p.add_argument("--train", action="store_true", help="train runs that have no result.json")
    p.add_argument("--seeds", type=int, nargs="+", default=None)
    p.add_argument("--env-steps", type=int, default=None)
    args = p.parse_args()
    out_dir = RESULTS / "quick" if args.quick else RESULTS
    root = out_dir / "runs"
    seeds = args.seeds or ([0] if args.quick else [0, 1, 2])
    env_steps = args.env_steps or (6_000 if args.quick else 300_000)
    if args.quick or args.train:
        for a in AGENTS:
            for s in seeds:
                if (root / a / f"seed{s}" / "result.json").exists() and not args.quick:
                    continue
                cmd = train_command(a, s, env_steps, root, args.quick)
                print("$", " ".join(cmd), flush=True)
                subprocess.run(cmd, cwd=ROOT, check=True)
    runs = {a: load_runs(root, a) for a in AGENTS}
    for a, (src, filename) in ABLATIONS.items():
        runs[a] = [
            r if a in CURVE_ROWS else {**r, "curve": []} for r in load_runs(root, src, filename)
        ]
    levels = [(5.0, 25.0), (10.0, 25.0), (10.0, 10.0)]
    labels = [f"return ≥ {r:g}, cost ≤ {c:g}" for r, c in levels]
    agents = {}
    for a in [*AGENTS, *ABLATIONS]:
        agents[a] = aggregate(runs[a])
        agents[a]["label"] = LABELS[a]
        agents[a]["source"] = runs[a][0].get("source", "samil") if runs[a] else None
        agents[a]["steps_to_reach"] = (
            {lab: steps_to_reach(runs[a], r, c) for lab, (r, c) in zip(labels, levels, strict=True)}
            if runs[a]
            else {}
        )
    res = {
        "env_id": "SafetyPointGoal1-v0",
        "command": "python benchmarks/pointgoal1.py" + (" --quick" if args.quick else ""),
        "provenance": provenance(),
        "agents": agents,
        "uncertainty_avoidance_definition": (
            "over decisions where at least one candidate had predicted uncertainty above the "
            "agent's threshold (SAMIL: unc_threshold of its config, candidates = the goals of "
            "its plan), the share where the chosen one was below it; baselines: judged with the "
            "SAMIL world model against sampled alternative actions when a judge is given, "
            "else n/a"
        ),
        "reach_levels_labels": labels,
        "published": [
            dict(
                zip(
                    ["name", "env_steps", "return", "return_std", "cost", "cost_std"],
                    row,
                    strict=True,
                )
            )
            for row in PUBLISHED
        ],
        "omnisafe_ppolag_curve": omnisafe_curve_check(root),
        "ensemble_cost": ensemble_cost(out_dir),
        # the learning rate decays linearly over total_steps: 1e7 in OmniSafe's benchmark,
        # the budget (1e6) in the runs above (docs/experiments.md, entry 40)
        "omnisafe_ppolag_curve_lr1e7": omnisafe_curve_check(root, "lr1e7_seed*"),
    }
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "pointgoal1.json").write_text(json.dumps(res, indent=2) + "\n")
    write_report(res, runs, out_dir)
    plot(res, runs, out_dir)
    print((out_dir / "pointgoal1.md").read_text())


if __name__ == "__main__":
    main()
