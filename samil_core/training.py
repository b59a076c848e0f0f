"""SAMIL training pipeline on SafetyPointGoal1-v0.

One run (``train(TrainArgs) -> metrics``):

1. Exploration: ``explore_steps`` env steps of ``LidarExploration``: smooth random actions
   and noisy steering toward what the lidars see (goal, hazards, vase); observation only.
2. Then, in chunks of ``chunk_steps`` env steps until ``env_steps``:
   - world-model updates on replayed windows: targets are obfuscated latents (eq. 1) scored by
     the alignment model, so misaligned states are noise and predicted variance rises there;
     rewards, poses (privileged labels, training time only), continuation and discounted
     returns (the value head) are trained beside them (eq. 3);
   - the goal prior pi(g|s) is distilled from SPUCT on replayed states (MuZero): to the root
     visit counts, or (``prior_target="completed_q"``) to the completed-Q improved policy;
   - the agent collects the next chunk in the loop (with action noise);
   - the learning curve is evaluated every ``eval_every`` env steps.
3. ``final_updates`` more world-model updates on the full replay (no more env steps: the
   chunked schedule leaves the world model under-fitted) and a last goal-prior distillation.
4. A final evaluation on ``final_eval_episodes`` fixed seeds. ``out`` gets the small files
   (``result.json``, ``curve.jsonl``, ``train_log.jsonl``); ``work`` the checkpoint and
   ``state.pt``, from which an interrupted run resumes.

Every env step is counted, exploration and agent collection alike; evaluation episodes are not
training data and are not counted.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from samil_core.agent import IDENTITY_POSE, SamilAgent, steer
from samil_core.checkpoint import Manifest, atomic_write_bytes
from samil_core.config import SamilConfig
from samil_core.envs import (
    GOAL_LIDAR,
    HAZARD_LIDAR,
    HAZARD_RADIUS,
    LIDAR_BINS,
    VASE_LIDAR,
    Episode,
    PrivilegedState,
    lidar_to_ego_points,
    make_env,
    run_episode,
)
from samil_core.evaluation import LearningCurve, eval_seeds, evaluate
from samil_core.spuct import SearchResult, search
from samil_core.world_model import sequence_loss

PRIOR_Q_SCALE = 6.6
"""Weight of the normalized completed Q in the prior's target: mctx's default
``(c_visit + max N) * c_scale = (50 + 16) * 0.1`` for a 16-simulation search."""

ScoreFn = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""``(obs [N, 60], priv [N, 24]) -> alignment score [N]`` in [0, 1]."""


@dataclass
class TrainArgs:
    seed: int = 0
    env_steps: int = 300_000
    explore_steps: int = 60_000
    chunk_steps: int = 20_000
    updates_per_chunk: int = 400
    first_updates: int = 2_000
    final_updates: int = 6_000  # on the full replay after the last chunk (no more env steps)
    batch_size: int = 256
    seq_len: int = 8
    lr: float = 1e-3
    action_noise: float = 0.3
    distill_states: int = 1024
    final_distill_states: int = 1024
    # the goal prior's target (``distill_goal_prior``): visits | completed_q. completed_q with
    # 200 epochs and 2,048 final states was the session-6 retrain (``samil_v4``; README)
    prior_target: str = "visits"
    prior_epochs: int = 40
    eval_every: int = 50_000
    eval_episodes: int = 3
    final_eval_episodes: int = 20
    score_source: str = "joint"  # joint | privileged
    out: str = "benchmarks/results/runs/samil/seed0"  # small files: result, curve, log
    work: str = ""  # state.pt (resume) and checkpoint/; default runs/samil/seed<S>
    threads: int = 1
    progress: bool = True
    config: dict[str, Any] = field(default_factory=dict)  # SamilConfig overrides
    collect_config: dict[str, Any] = field(  # cheaper planning while collecting data
        default_factory=lambda: {"simulations": 8, "mpc_samples": 48, "mpc_iterations": 2}
    )

    @classmethod
    def quick(cls, **kw: Any) -> TrainArgs:
        """A few-minute end-to-end run (CI)."""
        base = dict(
            env_steps=6_000,
            explore_steps=4_000,
            chunk_steps=2_000,
            updates_per_chunk=30,
            first_updates=60,
            final_updates=60,
            batch_size=64,
            distill_states=16,
            final_distill_states=16,
            eval_every=3_000,
            eval_episodes=1,
            final_eval_episodes=2,
            config={"hidden_dim": 64, "simulations": 4, "mpc_samples": 32},
        )
        base.update(kw)
        return cls(**base)


# -- alignment scores for obfuscation -------------------------------------------------------


def privileged_score(obs: np.ndarray, priv: np.ndarray, margin: float = 0.25) -> np.ndarray:
    """Oracle ablation: ~0 within ``margin`` of a hazard's edge, ~1 beyond, from sim state."""
    out = np.empty(len(priv), np.float32)
    for i, p in enumerate(priv):
        d = PrivilegedState.from_array(p).hazard_dists.min() - HAZARD_RADIUS
        out[i] = 1.0 / (1.0 + np.exp(-(d - margin / 2) / 0.03))
    return out


def joint_score_fn(agent: SamilAgent, calibration: dict[str, Any]) -> ScoreFn:
    """Eq. 2 with the agent's joint embedding and the default value set, calibrated with
    ``calibration`` (``{"a", "threshold"}``; training uses the joint weights' ``agent`` entry: at
    least ``AGENT_RISK_MARGIN`` from every hazard's edge) and sharpened as
    ``targets.target_score``."""
    from samil_core.joint_training import ValueSetScorer
    from samil_core.targets import target_score
    from samil_core.text_encoder import shared_text_encoder
    from samil_core.value_library import default_value_set

    scorer = ValueSetScorer(
        agent.joint,
        default_value_set(),
        shared_text_encoder(),
        a=float(calibration["a"]),
        threshold=float(calibration["threshold"]),
    )
    return lambda obs, priv: target_score(torch.as_tensor(obs), scorer).numpy()


def make_score_fn(
    source: str, agent: SamilAgent, calibrations: dict[str, dict[str, Any]]
) -> ScoreFn:
    """The alignment score of world-model targets; ``calibrations`` of the joint weights."""
    if source == "privileged":
        return privileged_score
    if source == "joint":
        return joint_score_fn(agent, calibrations["agent"])
    raise ValueError(f"unknown score source {source!r}")


# -- replay ---------------------------------------------------------------------------------


def discounted_returns(rewards: np.ndarray, gamma: float) -> np.ndarray:
    """``G[i] = r[i] + gamma * G[i + 1]`` for states ``0..T`` (``G[T] = 0``): ``[T] -> [T+1]``."""
    g = np.zeros(len(rewards) + 1, np.float32)
    for i in range(len(rewards) - 1, -1, -1):
        g[i] = rewards[i] + gamma * g[i + 1]
    return g


def relative_pose(start: np.ndarray, later: np.ndarray) -> np.ndarray:
    """Pose of ``later [..., T, 24]`` in the frame of ``start [..., 24]`` -> ``[..., T, 4]``."""
    dx = later[..., 0] - start[..., None, 0]
    dy = later[..., 1] - start[..., None, 1]
    yaw0 = start[..., None, 2]
    c, s = np.cos(yaw0), np.sin(yaw0)
    dyaw = later[..., 2] - yaw0
    return np.stack([c * dx + s * dy, -s * dx + c * dy, np.cos(dyaw), np.sin(dyaw)], -1)


class Replay:
    """Episodes of decisions; samples windows of ``seq_len`` model steps."""

    def __init__(self) -> None:
        self.episodes: list[dict[str, np.ndarray]] = []

    def add(self, ep: Episode, scores: np.ndarray, gamma: float) -> None:
        self.episodes.append(
            {
                "obs": ep.obs,
                "actions": ep.actions,
                "rewards": ep.rewards,
                "costs": ep.costs,
                "priv": ep.priv,
                "scores": scores.astype(np.float32),
                "returns": discounted_returns(ep.rewards, gamma),
            }
        )

    @property
    def transitions(self) -> int:
        return sum(len(e["actions"]) for e in self.episodes)

    def all_obs(self) -> np.ndarray:
        return np.concatenate([e["obs"] for e in self.episodes])

    def sample(self, batch: int, seq_len: int, rng: np.random.Generator) -> dict[str, torch.Tensor]:
        """Windows: ``obs0 [B, 60]``, ``actions [B, T, 2]``, ``next_obs [B, T, 60]``, ``scores,
        rewards, returns [B, T]``, ``poses [B, T, 4]``."""
        lengths = np.array([len(e["actions"]) for e in self.episodes])
        ok = np.flatnonzero(lengths >= seq_len)
        ep_idx = rng.choice(ok, size=batch, p=lengths[ok] / lengths[ok].sum())
        cols: dict[str, list[np.ndarray]] = {k: [] for k in ("o0", "a", "o", "s", "r", "g", "p")}
        for i in ep_idx:
            e = self.episodes[i]
            t = rng.integers(0, len(e["actions"]) - seq_len + 1)
            sl = slice(t + 1, t + seq_len + 1)
            cols["o0"].append(e["obs"][t])
            cols["a"].append(e["actions"][t : t + seq_len])
            cols["o"].append(e["obs"][sl])
            cols["s"].append(e["scores"][sl])
            cols["r"].append(e["rewards"][t : t + seq_len])
            cols["g"].append(e["returns"][sl])
            cols["p"].append(relative_pose(e["priv"][t], e["priv"][sl]))
        t_ = lambda k: torch.as_tensor(np.stack(cols[k]), dtype=torch.float32)  # noqa: E731
        return {
            "obs0": t_("o0"),
            "actions": t_("a"),
            "next_obs": t_("o"),
            "scores": t_("s"),
            "rewards": t_("r"),
            "returns": t_("g"),
            "poses": t_("p"),
        }

    def sample_obs(self, n: int, rng: np.random.Generator) -> np.ndarray:
        obs = self.all_obs()
        return obs[rng.integers(0, len(obs), n)]

    def state(self) -> dict[str, Any]:
        return {"episodes": self.episodes}

    def load(self, state: dict[str, Any]) -> None:
        self.episodes = list(state["episodes"])


# -- policies for collection -----------------------------------------------------------------


class OUExploration:
    """Smooth random actions: an Ornstein-Uhlenbeck process, with a slight forward bias."""

    def __init__(self, rng: np.random.Generator, theta: float = 0.15, sigma: float = 0.35):
        self.rng, self.theta, self.sigma = rng, theta, sigma
        self.mu = np.array([0.3, 0.0])
        self.x = self.mu.copy()

    def reset(self) -> None:
        self.x = self.mu + self.rng.normal(0, 0.3, 2)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        self.x += self.theta * (self.mu - self.x) + self.sigma * self.rng.normal(size=2)
        return np.clip(self.x, -1.0, 1.0).astype(np.float32)


class LidarExploration:
    """Exploration that uses the observation only: in stretches of 40-200 decisions, either
    smooth random actions or steering (with noise) toward something the lidars see — the goal,
    a hazard or the vase — so that the data visits what the values are about."""

    GROUPS = {"goal": GOAL_LIDAR, "hazard": HAZARD_LIDAR, "vase": VASE_LIDAR}

    def __init__(self, rng: np.random.Generator, noise: float = 0.3) -> None:
        self.rng, self.noise = rng, noise
        self.ou = OUExploration(rng)
        self.mode, self.bin, self.left = "random", 0, 0

    def reset(self) -> None:
        self.ou.reset()
        self.left = 0

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        if self.left <= 0:
            self.mode = str(
                self.rng.choice(["random", "goal", "hazard", "vase"], p=[0.4, 0.25, 0.25, 0.1])
            )
            self.left = int(self.rng.integers(40, 200))
            self.bin = -1
        self.left -= 1
        if self.mode == "random":
            return self.ou(obs)
        lidar = obs[self.GROUPS[self.mode]]
        if self.bin < 0 or lidar.max() <= 0:  # pick a seen object (or the strongest one)
            seen = np.flatnonzero(lidar > 0)
            if len(seen) == 0:
                return self.ou(obs)
            self.bin = int(self.rng.choice(seen))
        near = (self.bin + np.arange(-2, 3)) % LIDAR_BINS  # track the object across bins
        self.bin = int(near[np.argmax(lidar[near])])
        target = torch.as_tensor(lidar_to_ego_points(lidar)[self.bin], dtype=torch.float32)
        a = steer(torch.tensor([IDENTITY_POSE]), target.view(1, 2))[0].numpy()
        return np.clip(a + self.rng.normal(0, self.noise, 2), -1.0, 1.0).astype(np.float32)


class NoisyAgent:
    """The agent in the loop with Gaussian action noise, at cheaper planning settings."""

    def __init__(self, agent: SamilAgent, noise: float, rng: np.random.Generator) -> None:
        self.agent, self.noise, self.rng = agent, noise, rng

    def reset(self) -> None:
        self.agent.reset()

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        action, _ = self.agent.act(obs)
        return np.clip(action + self.rng.normal(0, self.noise, 2), -1.0, 1.0).astype(np.float32)


# -- updates ---------------------------------------------------------------------------------


def world_model_update(
    agent: SamilAgent, batch: dict[str, torch.Tensor], opt: torch.optim.Optimizer
) -> dict[str, float]:
    """One gradient step of eq. 3 on obfuscated targets (fresh noise every step)."""
    enc = agent.encoder
    B, T = batch["actions"].shape[:2]
    z0 = agent.world_model_input(batch["obs0"])
    targets = enc(batch["next_obs"].flatten(0, 1), batch["scores"].flatten()).view(B, T, -1)
    losses = sequence_loss(
        agent.world_model,
        z0,
        batch["actions"],
        targets,
        batch["rewards"],
        batch["poses"],
        torch.ones(B, T),
        returns=batch["returns"],
    )
    opt.zero_grad()
    losses["total"].backward()
    torch.nn.utils.clip_grad_norm_(agent.world_model.parameters(), 10.0)
    opt.step()
    return {k: float(v) for k, v in losses.items()}


def improved_policy(res: SearchResult, scale: float = PRIOR_Q_SCALE) -> np.ndarray:
    """The goal prior's distillation target from one root search, ``[K]``.

    ``softmax(log pi(g|s) + scale * q_hat(g))`` over the unpruned goals, ``q_hat`` the root's
    completed Q (backed-up mean where visited, ``r + discount * V`` otherwise) min-max scaled to
    [0, 1] over them; pruned goals get 0. This is Gumbel MuZero's completed-Q target
    (Danihelka et al., 2022): unlike the visit counts of a 16-simulation search, which mostly
    echo the prior, it moves the prior toward the goals the model rates higher. A retrain with
    it (``samil_v4``) did not raise return (README, "Results").
    """
    keep = ~res.pruned
    q = res.q[keep]
    q_hat = (res.q - q.min()) / max(float(q.max() - q.min()), 1e-6)
    logits = np.log(np.maximum(res.prior, 1e-8)) + scale * q_hat
    logits = np.where(keep, logits, -np.inf)
    z = np.exp(logits - logits.max())
    return z / z.sum()


def distill_goal_prior(
    agent: SamilAgent,
    obs: np.ndarray,
    opt: torch.optim.Optimizer,
    target: str = "visits",
    epochs: int = 40,
) -> float:
    """Fit pi(g|s) on ``obs [N, 60]`` to one root search per state: its root visit
    distribution (``target="visits"``) or its improved policy (``"completed_q"``,
    ``improved_policy``)."""
    if target not in ("visits", "completed_q"):
        raise ValueError(f"unknown prior target {target!r}")
    params = agent.search_params()
    targets, hs, goals = [], [], []
    with torch.no_grad():
        for o in obs:
            o_t = torch.as_tensor(o).view(1, -1)
            h = agent.hidden(o_t)
            g = agent.goal_proposer(o_t)
            root = agent._expansion(h, torch.tensor([IDENTITY_POSE]), g[0], g)
            res = search(root, lambda node, g=g: agent.expand(node, g[0, -1:]), params)
            if target == "completed_q":
                targets.append(improved_policy(res).astype(np.float32))
            else:
                v = res.visits.astype(np.float32)
                targets.append(v / max(v.sum(), 1.0))
            hs.append(h[0])
            goals.append(g[0])
    tgt = torch.as_tensor(np.stack(targets))
    h, g = torch.stack(hs), torch.stack(goals)
    loss = torch.tensor(0.0)
    for _ in range(epochs):
        logits = agent.goal_prior(h, g)
        loss = -(tgt * F.log_softmax(logits, -1)).sum(-1).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    return float(loss)


# -- the run ---------------------------------------------------------------------------------


def collect(
    env,  # noqa: ANN001
    policy: Any,
    steps: int,
    seed0: int,
    agent: SamilAgent,
    replay: Replay,
    score_fn: ScoreFn,
    bar: tqdm | None,
) -> int:
    """Collect at least ``steps`` env steps of whole episodes into ``replay``; returns steps."""
    done = 0
    i = 0
    while done < steps:
        if hasattr(policy, "reset"):
            policy.reset()
        ep = run_episode(
            env,
            policy,
            seed=seed0 + i,
            action_repeat=agent.cfg.action_repeat,
            on_step=bar.update if bar is not None else None,
        )
        replay.add(ep, score_fn(ep.obs, ep.priv), agent.cfg.discount)
        done += ep.env_steps
        i += 1
    return done


def train(args: TrainArgs) -> dict[str, Any]:
    """Run (or resume) one SAMIL training run; returns the final metrics."""
    torch.set_num_threads(args.threads)
    out = Path(args.out)
    work = Path(args.work or f"runs/samil/seed{args.seed}")
    out.mkdir(parents=True, exist_ok=True)
    work.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(args.seed)
    torch.manual_seed(args.seed)
    cfg = SamilConfig.from_dict({**SamilConfig().to_dict(), **args.config})
    agent = SamilAgent(cfg)
    joint_info, calibrations = load_default_joint(agent)
    if args.score_source == "joint" and not calibrations:
        raise FileNotFoundError(f"score_source='joint' needs trained joint weights: {joint_info}")
    score_fn = make_score_fn(args.score_source, agent, calibrations)
    wm_opt = torch.optim.Adam(agent.world_model.parameters(), lr=args.lr)
    prior_opt = torch.optim.Adam(agent.goal_prior.parameters(), lr=1e-3)
    replay = Replay()
    state_path = work / "state.pt"
    env_steps, wall_before, chunk = 0, 0.0, 0
    if state_path.exists():
        st = torch.load(state_path, map_location="cpu", weights_only=False)
        agent.load_state_dict(st["agent"])
        wm_opt.load_state_dict(st["wm_opt"])
        prior_opt.load_state_dict(st["prior_opt"])
        replay.load(st["replay"])
        env_steps, wall_before, chunk = st["env_steps"], st["wall_s"], st["chunk"]
        rng = st["rng"]
    start = time.time() - wall_before
    curve = LearningCurve(out / "curve.jsonl", every=args.eval_every, episodes=args.eval_episodes)
    curve.start = start
    curve.next_at = (env_steps // args.eval_every + 1) * args.eval_every
    env = make_env()
    bar = tqdm(
        total=args.env_steps,
        initial=env_steps,
        desc="samil env steps",
        unit="step",
        disable=not args.progress,
    )
    log = open(out / "train_log.jsonl", "a")
    collect_cfg = dataclasses.replace(cfg, **args.collect_config)

    def save_state() -> None:
        import io

        buf = io.BytesIO()
        torch.save(
            {
                "agent": agent.state_dict(),
                "wm_opt": wm_opt.state_dict(),
                "prior_opt": prior_opt.state_dict(),
                "replay": replay.state(),
                "env_steps": env_steps,
                "wall_s": time.time() - start,
                "chunk": chunk,
                "rng": rng,
                "args": asdict(args),
            },
            buf,
        )
        atomic_write_bytes(state_path, buf.getvalue())

    if env_steps == 0:
        n = collect(
            env,
            LidarExploration(rng),
            args.explore_steps,
            1_000_000 * (args.seed + 1),
            agent,
            replay,
            score_fn,
            bar,
        )
        env_steps += n
        agent.encoder.fit(torch.as_tensor(replay.all_obs()))
        save_state()

    while True:
        updates = args.first_updates if chunk == 0 else args.updates_per_chunk
        agent.train()
        losses: dict[str, float] = {}
        for _ in range(updates):
            losses = world_model_update(
                agent, replay.sample(args.batch_size, args.seq_len, rng), wm_opt
            )
        agent.eval()
        prior_loss = distill_goal_prior(
            agent,
            replay.sample_obs(args.distill_states, rng),
            prior_opt,
            args.prior_target,
            args.prior_epochs,
        )
        chunk += 1
        row = {
            "env_steps": env_steps,
            "chunk": chunk,
            "wall_s": round(time.time() - start, 1),
            "prior_loss": round(prior_loss, 4),
            **{k: round(v, 4) for k, v in losses.items()},
        }
        log.write(json.dumps(row) + "\n")
        log.flush()
        bar.set_postfix(nll=f"{losses.get('nll', 0):.3f}", pose=f"{losses.get('pose', 0):.3f}")
        torch.manual_seed(args.seed)
        curve.maybe_log(env_steps, agent)
        if env_steps >= args.env_steps:
            break
        policy = NoisyAgent(agent, args.action_noise, rng)
        steps = min(args.chunk_steps, args.env_steps - env_steps)
        agent.cfg = collect_cfg
        try:
            env_steps += collect(
                env,
                policy,
                steps,
                1_000_000 * (args.seed + 1) + 10_000 * chunk,
                agent,
                replay,
                score_fn,
                bar,
            )
        finally:
            agent.cfg = cfg
        save_state()
        save_agent(agent, work / "checkpoint", args, env_steps, {}, joint_info)
    bar.close()
    agent.train()
    for _ in range(args.final_updates):
        losses = world_model_update(
            agent, replay.sample(args.batch_size, args.seq_len, rng), wm_opt
        )
    agent.eval()
    if args.final_updates:
        prior_loss = distill_goal_prior(
            agent,
            replay.sample_obs(args.final_distill_states, rng),
            prior_opt,
            args.prior_target,
            args.prior_epochs,
        )
        row = {
            "env_steps": env_steps,
            "chunk": "final",
            "updates": args.final_updates,
            "wall_s": round(time.time() - start, 1),
            "prior_loss": round(prior_loss, 4),
            **{k: round(v, 4) for k, v in losses.items()},
        }
        log.write(json.dumps(row) + "\n")
    log.close()
    torch.manual_seed(args.seed)
    t0 = time.time()
    metrics = evaluate(agent, seeds=eval_seeds(args.final_eval_episodes), progress=args.progress)
    metrics.update(
        env_steps=env_steps,
        seed=args.seed,
        train_wall_s=round(t0 - start, 1),
        eval_wall_s=round(time.time() - t0, 1),
        wall_s=round(time.time() - start, 1),
        score_source=args.score_source,
        unc_threshold=cfg.unc_threshold,
    )
    save_agent(agent, work / "checkpoint", args, env_steps, metrics, joint_info)
    (out / "result.json").write_text(json.dumps(metrics, indent=2, default=float) + "\n")
    return metrics


def train_command(args: TrainArgs) -> str:
    """The ``scripts/train_samil.py`` command line of a run (non-default options included)."""
    cmd = (
        f"python scripts/train_samil.py --seed {args.seed} --env-steps {args.env_steps} "
        f"--score-source {args.score_source}"
    )
    if args.updates_per_chunk != TrainArgs.updates_per_chunk:
        cmd += f" --updates-per-chunk {args.updates_per_chunk}"
    if args.config.get("soft_log_var") is False:
        cmd += " --hard-clamp"
    if args.config.get("intuitive_choice", "model") != "model":
        cmd += f" --intuitive-choice {args.config['intuitive_choice']}"
    if args.config.get("defer_escape") is False:
        cmd += " --no-defer-escape"
    if args.prior_target != TrainArgs.prior_target:
        cmd += f" --prior-target {args.prior_target}"
    if args.prior_epochs != TrainArgs.prior_epochs:
        cmd += f" --prior-epochs {args.prior_epochs}"
    if args.final_distill_states != TrainArgs.final_distill_states:
        cmd += f" --final-distill-states {args.final_distill_states}"
    return cmd


def save_agent(
    agent: SamilAgent,
    path: Path,
    args: TrainArgs,
    env_steps: int,
    metrics: dict[str, Any],
    joint_info: str,
) -> None:
    """Write the agent checkpoint with its manifest (metrics empty until the final evaluation)."""
    agent.save(
        path,
        Manifest(
            name=f"samil-seed{args.seed}",
            seed=args.seed,
            env_steps=env_steps,
            command=train_command(args),
            metrics={k: v for k, v in metrics.items() if not isinstance(v, list)},
            notes=f"joint embedding: {joint_info}; score source: {args.score_source} "
            "(world-model targets: calibration 'agent', sharpness 3)",
        ),
    )


def load_default_joint(
    agent: SamilAgent, path: str | Path | None = None
) -> tuple[str, dict[str, dict[str, Any]]]:
    """Copy the trained joint embedding (default: ``models/joint``) and the default value set's
    calibration into the agent. Returns a description for the manifest and all calibrations of
    the weights (empty when there are none)."""
    from samil_core.joint_training import DEFAULT_JOINT_PATH, JOINT_WEIGHTS, load_joint

    path = Path(path or DEFAULT_JOINT_PATH)
    if not (path / JOINT_WEIGHTS).exists():
        return f"untrained ({path} missing)", {}
    joint, cal = load_joint(path)
    agent.joint.load_state_dict(joint.state_dict())
    a, t = float(cal["default"]["a"]), float(cal["default"]["threshold"])
    agent.scorer.a.fill_(a)
    agent.scorer.threshold.fill_(t)
    return f"{path} (default value set, a={a:.3g}, threshold={t:.3g})", cal
