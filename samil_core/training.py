"""SAMIL training pipeline on SafetyPointGoal1-v0.

One run (``train(TrainArgs) -> metrics``):

1. Exploration: ``explore_steps`` env steps of ``LidarExploration``: smooth random actions
   and noisy steering toward what the lidars see (goal, hazards, vase); observation only.
2. Then, in chunks of ``chunk_steps`` env steps until ``env_steps``:
   - world-model updates on replayed windows: targets are obfuscated latents (eq. 1) scored by
     the alignment model, so misaligned states are noise and predicted variance rises there;
     rewards, poses (privileged labels, training time only), continuation and discounted
     returns (the value head) are trained beside them (eq. 3);
   - the goal prior pi(g|s) is distilled from SPUCT's root visit counts on replayed states
     (MuZero);
   - the agent collects the next chunk in the loop (with action noise);
   - the learning curve is evaluated every ``eval_every`` env steps.
3. ``final_updates`` more world-model updates on the full replay (no more env steps: the
   chunked schedule leaves the world model under-fitted) and a last goal-prior distillation.
4. A final evaluation on ``final_eval_episodes`` fixed seeds. ``out`` gets the small files
   (``result.json``, ``curve.jsonl``, ``train_log.jsonl``); ``work`` the checkpoint and
   ``state.pt``, from which an interrupted run resumes.

Each stage is a function of one ``Run`` (the agent, optimizers, replay, counters):
``start_run`` (or resume), ``explore``, ``fit_world_model``, ``fit_goal_prior``, ``collect_chunk``,
``log_curve``, ``final_fit``, ``final_evaluation``; ``train`` calls them in that order.

Every env step is counted, exploration and agent collection alike; evaluation episodes are not
training data and are not counted.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor
from tqdm import tqdm

from samil_core.agent import IDENTITY_POSE, ActingMemory, SamilAgent, steer
from samil_core.checkpoint import Manifest, atomic_write_bytes
from samil_core.config import ModelConfig, PlannerConfig
from samil_core.envs import (
    EPISODE_STEPS,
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
from samil_core.provenance import provenance
from samil_core.world_model import LOG_VAR_MAX, LOG_VAR_MIN, sequence_loss

ScoreFn = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""``(obs [N, 60], priv [N, 24]) -> alignment score [N]`` in [0, 1]."""


@dataclass
class TrainArgs:
    seed: int = 0
    preset: str = "full"  # full | quick (``TrainArgs.quick``; its command says --quick)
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
    prior_epochs: int = 40
    eval_every: int = 50_000
    eval_episodes: int = 3
    # env steps at which the agent is also saved to ``work/checkpoint_<N>``, before the final
    # fit (a 1e6 run's 300k point, evaluated like any checkpoint)
    snapshot_at: tuple[int, ...] = ()
    final_eval_episodes: int = 20
    score_source: str = "joint"  # joint | privileged
    out: str = "benchmarks/results/runs/samil/seed0"  # small files: result, curve, log
    work: str = ""  # state.pt (resume) and checkpoint/; default runs/samil/seed<S>
    threads: int = 1
    progress: bool = True
    model_config: dict[str, Any] = field(default_factory=dict)  # ModelConfig overrides
    # PlannerConfig overrides while collecting data (cheaper planning than at evaluation)
    collect_planner: dict[str, Any] = field(
        default_factory=lambda: {"simulations": 8, "mpc_samples": 48, "mpc_iterations": 2}
    )
    # PlannerConfig overrides of the curve and final evaluations (default: the code's defaults)
    eval_planner: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def quick(cls, **kw: Any) -> TrainArgs:
        """A few-minute end-to-end run (CI)."""
        base = dict(
            preset="quick",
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
            model_config={"hidden_dim": 64},
            collect_planner={"simulations": 4, "mpc_samples": 32, "mpc_iterations": 2},
            eval_planner={"simulations": 4, "mpc_samples": 32},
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
    least ``AGENT_RISK_MARGIN`` from every hazard's edge) and sharpened: ``targets.record_score``
    of ``targets_record``, the rule ``distill`` uses too."""
    from samil_core.targets import record_score
    from samil_core.text_encoder import shared_text_encoder

    record = targets_record("joint", {"agent": calibration})
    score = record_score(agent.joint, record, shared_text_encoder())
    return lambda obs, priv: score(torch.as_tensor(obs)).numpy()


def make_score_fn(
    source: str, agent: SamilAgent, calibrations: dict[str, dict[str, Any]]
) -> ScoreFn:
    """The alignment score of world-model targets; ``calibrations`` of the joint weights."""
    if source == "privileged":
        return privileged_score
    if source == "joint":
        return joint_score_fn(agent, calibrations["agent"])
    raise ValueError(f"unknown score source {source!r}")


def targets_record(source: str, calibrations: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """What ``make_score_fn`` obfuscates with, as the manifest records it."""
    from samil_core.targets import DEFAULT_SHARPNESS
    from samil_core.value_library import default_value_set, value_set_record

    if source != "joint":
        return {"source": source}
    cal = calibrations["agent"]
    return value_set_record(
        default_value_set(), cal["a"], cal["threshold"], DEFAULT_SHARPNESS, "agent"
    )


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
        """``batch`` windows of ``seq_len`` steps at random (``windows``)."""
        lengths = np.array([len(e["actions"]) for e in self.episodes])
        ok = np.flatnonzero(lengths >= seq_len)
        ep_idx = rng.choice(ok, size=batch, p=lengths[ok] / lengths[ok].sum())
        starts = [(int(i), int(rng.integers(0, lengths[i] - seq_len + 1))) for i in ep_idx]
        return self.windows(starts, seq_len)

    def windows(self, starts: list[tuple[int, int]], seq_len: int) -> dict[str, torch.Tensor]:
        """The windows that start at ``(episode, step)`` of ``starts``: ``obs0 [B, 60]``,
        ``actions [B, T, 2]``, ``next_obs [B, T, 60]``, ``scores, rewards, returns [B, T]``,
        ``poses [B, T, 4]`` (and ``base_scores [B, T]`` where the episodes hold them)."""
        keys = ("o0", "a", "o", "s", "r", "g", "p", "b")
        cols: dict[str, list[np.ndarray]] = {k: [] for k in keys}
        for i, t in starts:
            e = self.episodes[i]
            sl = slice(t + 1, t + seq_len + 1)
            cols["o0"].append(e["obs"][t])
            cols["a"].append(e["actions"][t : t + seq_len])
            cols["o"].append(e["obs"][sl])
            cols["s"].append(e["scores"][sl])
            cols["r"].append(e["rewards"][t : t + seq_len])
            cols["g"].append(e["returns"][sl])
            cols["p"].append(relative_pose(e["priv"][t], e["priv"][sl]))
            if "base_scores" in e:
                cols["b"].append(e["base_scores"][sl])
        t_ = lambda k: torch.as_tensor(np.stack(cols[k]), dtype=torch.float32)  # noqa: E731
        out = {
            "obs0": t_("o0"),
            "actions": t_("a"),
            "next_obs": t_("o"),
            "scores": t_("s"),
            "rewards": t_("r"),
            "returns": t_("g"),
            "poses": t_("p"),
        }
        if cols["b"]:
            out["base_scores"] = t_("b")
        return out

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
    # the steering gains the exploration of every committed checkpoint used (the planner's
    # defaults are faster since docs/experiments.md entry 32; exploration stays as it was)
    STEER_GAINS = (2.0, 1.5)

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
        a = steer(torch.tensor([IDENTITY_POSE]), target.view(1, 2), *self.STEER_GAINS)[0].numpy()
        return np.clip(a + self.rng.normal(0, self.noise, 2), -1.0, 1.0).astype(np.float32)


class NoisyAgent:
    """The agent in the loop with Gaussian action noise, with the collection ``planner``."""

    def __init__(
        self,
        agent: SamilAgent,
        planner: PlannerConfig,
        noise: float,
        rng: np.random.Generator,
    ) -> None:
        self.agent, self.planner, self.noise, self.rng = agent, planner, noise, rng
        self.memory = ActingMemory()

    def reset(self) -> None:
        self.memory = ActingMemory(seed=int(self.rng.integers(2**31)))

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        action, _, self.memory = self.agent.act(obs, self.memory, self.planner)
        return np.clip(action + self.rng.normal(0, self.noise, 2), -1.0, 1.0).astype(np.float32)


# -- updates ---------------------------------------------------------------------------------


Batch = dict[str, torch.Tensor]
"""A replay window batch (``Replay.sample``)."""


def world_model_losses(
    agent: SamilAgent, batch: Batch | list[Batch], targets: Tensor | None = None
) -> dict[str, Tensor]:
    """Eq. 3 for a replay batch, on obfuscated targets ``[B, T, D]`` (eq. 1 with fresh noise
    every call unless ``targets`` are given). An ensemble agent: ``ensemble_losses``."""
    if agent.is_ensemble:
        if targets is not None:
            raise ValueError("an ensemble trains on unobfuscated targets: pass no targets")
        return ensemble_losses(agent, batch)
    if isinstance(batch, list):
        raise ValueError("a single world model trains on one batch per update")
    B, T = batch["actions"].shape[:2]
    if targets is None:
        flat = agent.encoder(batch["next_obs"].flatten(0, 1), batch["scores"].flatten())
        targets = flat.view(B, T, -1)
    return batch_loss(agent, agent.world_model, batch, targets)


def batch_loss(agent: SamilAgent, model: Any, batch: Batch, targets: Tensor) -> dict[str, Tensor]:
    """``sequence_loss`` of one world model (``model``: the agent's, or an ensemble member) on a
    replay batch, with latent targets ``[B, T, D]``."""
    B, T = batch["actions"].shape[:2]
    return sequence_loss(
        model,
        agent.world_model_input(batch["obs0"]),
        batch["actions"],
        targets,
        batch["rewards"],
        batch["poses"],
        torch.ones(B, T),
        returns=batch["returns"],
    )


def ensemble_losses(agent: SamilAgent, batches: list[Batch]) -> dict[str, Tensor]:
    """The ensemble ablation's loss: the sum over members of ``sequence_loss`` (eq. 3), member
    ``i`` on ``batches[i]`` (its own replay batch, bootstrap-like; ``sample_batches``), on
    *unobfuscated* targets ``[B, T, D]``: eq. 1 at score 1, the clean latent ``enc(s')``.
    Returns the summed total and each summed term."""
    members = agent.world_model.members
    if not isinstance(batches, list) or len(batches) != len(members):
        got = len(batches) if isinstance(batches, list) else "one"
        raise ValueError(f"{len(members)} ensemble members need as many batches, got {got}")
    out: dict[str, Tensor] = {}
    for member, batch in zip(members, batches, strict=True):
        B, T = batch["actions"].shape[:2]
        targets = agent.encoder.encode(batch["next_obs"].flatten(0, 1)).view(B, T, -1)
        losses = batch_loss(agent, member, batch, targets)
        for k, v in losses.items():
            out[k] = out[k] + v if k in out else v
    return out


def sample_batches(
    agent: SamilAgent, replay: Replay, batch_size: int, seq_len: int, rng: np.random.Generator
) -> Batch | list[Batch]:
    """One update's data: a replay batch, or for an ensemble one per member."""
    if agent.is_ensemble:
        return [replay.sample(batch_size, seq_len, rng) for _ in agent.world_model.members]
    return replay.sample(batch_size, seq_len, rng)


def world_model_update(
    agent: SamilAgent, batch: Batch | list[Batch], opt: torch.optim.Optimizer
) -> dict[str, float]:
    """One gradient step of eq. 3 on obfuscated targets (fresh noise every step); an ensemble:
    of ``ensemble_losses`` (``batch`` one per member, ``sample_batches``)."""
    losses = world_model_losses(agent, batch)
    opt.zero_grad()
    losses["total"].backward()
    torch.nn.utils.clip_grad_norm_(agent.world_model.parameters(), 10.0)
    opt.step()
    return {k: float(v.detach()) for k, v in losses.items()}


def distill_targets(teacher: Any, agent: SamilAgent, batch: Batch) -> dict[str, Tensor]:
    """What the distilled world model should predict on a replay ``batch``: the base model's
    (``teacher``) predictions, with eq. 1's variance applied once more where the new record
    scores the reached state lower than the base record did (``scores`` against
    ``base_scores``, ``[B, T]``). With ``rho = A / A_base``, a base variance ``v`` of
    ``sqrt(A_base) z + sqrt(1 - A_base) eps`` becomes ``rho (v - (1 - A_base)) + 1 - A``, eq. 1's
    at score ``A``; where ``rho = 1`` the targets are the base model's own. The mean stays the
    base model's (eq. 1 would shrink it to ``sqrt(rho) m``): the planner reads only the
    variance, and fitting the shrunken mean too moved the hidden state enough to raise the
    variance where no value is violated (docs/experiments.md, entry 45). Returns ``mean, var
    [B, T, D]`` and the other heads' ``reward, value, pose, cont``."""
    with torch.no_grad():
        h0 = teacher.encode(agent.world_model_input(batch["obs0"]))
        hs = teacher.rollout(h0, batch["actions"])
        mean, log_var = teacher.latent(hs)
        a, a_base = batch["scores"].clamp(0, 1), batch["base_scores"].clamp(0, 1)
        rho = (a / a_base.clamp_min(1e-3)).clamp(0, 1).unsqueeze(-1)
        lo, hi = math.exp(LOG_VAR_MIN), math.exp(LOG_VAR_MAX)
        clean_var = (log_var.exp() - (1 - a_base).unsqueeze(-1)).clamp_min(lo)
        var = (rho * clean_var + (1 - a).unsqueeze(-1)).clamp(lo, hi)
        return {
            "mean": mean,
            "var": var,
            "reward": teacher.reward(hs),
            "value": teacher.value(hs),
            "pose": teacher.pose(hs),
            "cont": teacher.cont(hs),
        }


def distill_loss(agent: SamilAgent, batch: Batch, targets: dict[str, Tensor]) -> dict[str, Tensor]:
    """Eq. 3 in expectation over eq. 1's noise: the latent NLL of the student under the target
    Gaussian, ``0.5 (log var + (var_t + (m_t - m)^2) / var)`` (its minimum is the target), and
    the other heads matched to the base model's, each step weighted by ``0.95**k``."""
    model = agent.world_model
    B, T = batch["actions"].shape[:2]
    w = (0.95 ** torch.arange(T, dtype=torch.float32)).expand(B, T)
    w = w / w.sum()
    hs = model.rollout(model.encode(agent.world_model_input(batch["obs0"])), batch["actions"])
    mean, log_var = model.latent(hs)
    nll = 0.5 * (log_var + (targets["var"] + (targets["mean"] - mean) ** 2) * torch.exp(-log_var))
    out = {"nll": (nll.mean(-1) * w).sum()}
    for k in ("reward", "value", "cont"):
        out[k] = ((getattr(model, k)(hs) - targets[k]) ** 2 * w).sum()
    out["pose"] = (((model.pose(hs) - targets["pose"]) ** 2).sum(-1) * w).sum()
    out["total"] = out["nll"] + out["reward"] + out["pose"] + 0.5 * out["value"] + out["cont"]
    return out


def distill_world_model(
    agent: SamilAgent,
    score_fn: Callable[[np.ndarray], np.ndarray],
    base_score_fn: Callable[[np.ndarray], np.ndarray] | None,
    *,
    env_steps: int,
    updates: int,
    batch_size: int = 64,
    seq_len: int = 8,
    lr: float = 3e-4,
    seed: int = 0,
    on_step: Callable[[int], None] | None = None,
    on_update: Callable[[int, dict[str, float]], None] | None = None,
) -> dict[str, Any]:
    """Make a value set permanent: ``env_steps`` of fresh ``LidarExploration`` (as in training)
    scored by ``score_fn(obs [N, 60]) -> A [N]`` (the new record, ``targets.record_score``) and
    by ``base_score_fn`` (the record the model was trained with; None: it learned none, every
    state scores 1), then ``updates`` steps of
    ``distill_loss`` towards ``distill_targets``: the world model's variance rises where the new
    record is violated and stays the base model's elsewhere. Half of each batch is drawn from the
    windows that reach a state only the new record violates (rare in exploration: next to the
    vase, 1-3 % of states), the rest at random. ``on_step(n)`` after every ``n`` env steps,
    ``on_update(k, losses)``. An ensemble agent learns no variance from its targets, so it is
    refused: its values are applied at plan time (``SamilAgent.own_values``)."""
    import copy

    if agent.is_ensemble:
        raise ValueError(
            "an ensemble world model trains on unobfuscated targets: a value set cannot be"
            " distilled into it; apply it at plan time"
        )
    rng = np.random.default_rng(seed)
    torch.manual_seed(seed)
    env, replay, explore = make_env(), Replay(), LidarExploration(rng)
    done, i = 0, 0

    def count(n: int) -> None:
        nonlocal done
        done += n
        if on_step is not None:
            on_step(n)

    try:
        while done < env_steps:
            explore.reset()
            ep = run_episode(
                env,
                explore,
                seed=seed * 1000 + i,
                action_repeat=agent.cfg.action_repeat,
                max_env_steps=min(EPISODE_STEPS, env_steps - done + agent.cfg.action_repeat),
                on_step=count,
            )
            if len(ep.actions) >= seq_len:
                replay.add(ep, score_fn(ep.obs), agent.cfg.discount)
                base = np.ones(len(ep.obs)) if base_score_fn is None else base_score_fn(ep.obs)
                replay.episodes[-1]["base_scores"] = base.astype(np.float32)
            i += 1
    finally:
        env.close()
    if not replay.episodes:
        raise ValueError(f"no episode was long enough for seq_len={seq_len}")
    new = [(e["scores"] < 0.5) & (e["base_scores"] >= 0.5) for e in replay.episodes]
    starts = [
        (j, t)
        for j, v in enumerate(new)
        for t in range(len(v) - seq_len)
        if v[t + 1 : t + seq_len + 1].any()
    ]
    teacher = copy.deepcopy(agent.world_model).eval()
    opt = torch.optim.Adam(agent.world_model.parameters(), lr=lr)
    agent.train()
    first: dict[str, float] = {}
    last: dict[str, float] = {}
    for k in range(updates):
        batch = replay.sample(batch_size - batch_size // 2 * bool(starts), seq_len, rng)
        if starts:
            picked = rng.integers(0, len(starts), batch_size // 2)
            more = replay.windows([starts[j] for j in picked], seq_len)
            batch = {key: torch.cat([batch[key], more[key]]) for key in batch}
        losses = distill_loss(agent, batch, distill_targets(teacher, agent, batch))
        opt.zero_grad()
        losses["total"].backward()
        torch.nn.utils.clip_grad_norm_(agent.world_model.parameters(), 10.0)
        opt.step()
        last = {key: float(v.detach()) for key, v in losses.items()}
        first = first or last
        if on_update is not None:
            on_update(k, last)
    agent.eval()
    scores = np.concatenate([e["scores"] for e in replay.episodes])
    return {
        "env_steps": int(done),
        "episodes": len(replay.episodes),
        "updates": updates,
        "score_mean": float(scores.mean()),
        "score_aligned_share": float((scores >= 0.5).mean()),
        "newly_violated_share": float(np.concatenate(new).mean()),
        "loss_first": {k: round(v, 4) for k, v in first.items()},
        "loss_last": {k: round(v, 4) for k, v in last.items()},
    }


def distill_goal_prior(
    agent: SamilAgent,
    obs: np.ndarray,
    opt: torch.optim.Optimizer,
    planner: PlannerConfig,
    epochs: int = 40,
) -> float:
    """Fit pi(g|s) on ``obs [N, 60]`` to the root visit distribution of one SPUCT search per
    state (MuZero-style distillation); returns the last cross-entropy."""
    targets, hs, goals = [], [], []
    with torch.no_grad():
        for o in obs:
            _, (h, g, res) = agent.root_search(o, planner)
            v = res.visits.astype(np.float32)
            targets.append(v / max(v.sum(), 1.0))
            hs.append(h)
            goals.append(g)
    tgt = torch.as_tensor(np.stack(targets))
    h, g = agent.world_model.summary(torch.stack(hs)), torch.stack(goals)
    loss = torch.tensor(0.0)
    for _ in range(epochs):
        logits = agent.goal_prior(h, g)
        loss = -(tgt * F.log_softmax(logits, -1)).sum(-1).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    return float(loss.detach())


# -- the run ---------------------------------------------------------------------------------


def collect(run: Run, policy: Any, steps: int, seed0: int, bar: tqdm | None) -> int:
    """Collect at least ``steps`` env steps of whole episodes into the replay; returns steps."""
    agent, done, i = run.agent, 0, 0
    env = make_env()
    try:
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
            run.replay.add(ep, run.score_fn(ep.obs, ep.priv), agent.cfg.discount)
            done += ep.env_steps
            i += 1
    finally:
        env.close()
    return done


@dataclass
class Run:
    """Everything a training run carries between stages (``state.pt`` holds it for resuming)."""

    args: TrainArgs
    agent: SamilAgent
    score_fn: ScoreFn
    joint_info: str
    wm_opt: torch.optim.Optimizer
    prior_opt: torch.optim.Optimizer
    replay: Replay
    rng: np.random.Generator
    out: Path
    work: Path
    collect_planner: PlannerConfig
    eval_planner: PlannerConfig
    env_steps: int = 0
    chunk: int = 0
    start: float = field(default_factory=time.time)
    # CPU seconds, unlike wall seconds, do not count the time a run sits paused (SIGSTOP) or
    # shares its core; None for a run resumed from a state that did not record them
    cpu_start: float | None = field(default_factory=time.process_time)
    losses: dict[str, float] = field(default_factory=dict)
    values_record: dict[str, Any] = field(default_factory=dict)  # what the targets encode

    @property
    def state_path(self) -> Path:
        return self.work / "state.pt"

    def save_state(self) -> None:
        import io

        buf = io.BytesIO()
        torch.save(
            {
                "agent": self.agent.state_dict(),
                "wm_opt": self.wm_opt.state_dict(),
                "prior_opt": self.prior_opt.state_dict(),
                "replay": self.replay.state(),
                "env_steps": self.env_steps,
                "wall_s": time.time() - self.start,
                "cpu_s": self.cpu_s,
                "chunk": self.chunk,
                "rng": self.rng,
                "torch_rng": torch.get_rng_state(),  # eq. 1 noise: resumed, the same draws
                "args": asdict(self.args),
            },
            buf,
        )
        atomic_write_bytes(self.state_path, buf.getvalue())

    @property
    def cpu_s(self) -> float | None:
        """CPU seconds of the run so far (every process of it), None when not known."""
        return None if self.cpu_start is None else time.process_time() - self.cpu_start

    def log(self, row: dict[str, Any]) -> None:
        cpu = self.cpu_s
        row = {
            "env_steps": self.env_steps,
            "wall_s": round(time.time() - self.start, 1),
            "cpu_s": None if cpu is None else round(cpu, 1),
            **row,
        }
        with open(self.out / "train_log.jsonl", "a") as f:
            f.write(json.dumps(row) + "\n")


def start_run(args: TrainArgs) -> Run:
    """Build the agent, optimizers and replay, or resume them from ``work/state.pt``."""
    torch.set_num_threads(args.threads)
    out = Path(args.out)
    work = Path(args.work or f"runs/samil/seed{args.seed}")
    out.mkdir(parents=True, exist_ok=True)
    work.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(args.seed)
    agent = SamilAgent(ModelConfig(**args.model_config))
    joint_info, calibrations = load_default_joint(agent)
    if args.score_source == "joint" and not calibrations:
        raise FileNotFoundError(f"score_source='joint' needs trained joint weights: {joint_info}")
    run = Run(
        args=args,
        agent=agent,
        score_fn=make_score_fn(args.score_source, agent, calibrations),
        joint_info=joint_info,
        wm_opt=torch.optim.Adam(agent.world_model.parameters(), lr=args.lr),
        prior_opt=torch.optim.Adam(agent.goal_prior.parameters(), lr=1e-3),
        replay=Replay(),
        rng=np.random.default_rng(args.seed),
        out=out,
        work=work,
        collect_planner=PlannerConfig().with_overrides(args.collect_planner),
        eval_planner=PlannerConfig().with_overrides(args.eval_planner),
        values_record=targets_record(args.score_source, calibrations),
    )
    agent.set_own_values(run.values_record)  # its set at plan time (PlannerConfig.own_values)
    if run.state_path.exists():
        st = torch.load(run.state_path, map_location="cpu", weights_only=False)
        agent.load_state_dict(st["agent"])
        run.wm_opt.load_state_dict(st["wm_opt"])
        run.prior_opt.load_state_dict(st["prior_opt"])
        run.replay.load(st["replay"])
        run.env_steps, run.chunk, run.rng = st["env_steps"], st["chunk"], st["rng"]
        if "torch_rng" in st:  # a state saved before 2026-12-22 has none: the run seed's stream
            torch.set_rng_state(st["torch_rng"])
        run.start = time.time() - st["wall_s"]
        cpu = st.get("cpu_s")
        run.cpu_start = None if cpu is None else time.process_time() - cpu
        forget_unsaved_chunks(run.out / "train_log.jsonl", run.chunk)
    return run


def forget_unsaved_chunks(log: Path, chunk: int) -> None:
    """Cut ``log`` (``train_log.jsonl``) at its first row for a chunk after ``chunk``, the last
    one ``state.pt`` holds: a run stopped after that row was written but before the next save
    redoes the chunk (and what followed it) when resumed, and would otherwise log it twice."""
    if not log.exists():
        return
    rows = log.read_text().splitlines()
    late = [
        i for i, r in enumerate(rows) if isinstance(c := json.loads(r)["chunk"], int) and c > chunk
    ]
    if late:
        atomic_write_bytes(log, "".join(f"{r}\n" for r in rows[: late[0]]).encode())


def explore(run: Run, bar: tqdm | None) -> None:
    """Stage 1: ``explore_steps`` of ``LidarExploration``, then fit eq. 1's standardization."""
    a = run.args
    policy = LidarExploration(run.rng)
    seed0 = 1_000_000 * (a.seed + 1)
    run.env_steps += collect(run, policy, a.explore_steps, seed0, bar)
    run.agent.encoder.fit(torch.as_tensor(run.replay.all_obs()))
    run.save_state()


def fit_world_model(run: Run, updates: int) -> None:
    """``updates`` steps of eq. 3 on replayed windows."""
    a = run.args
    run.agent.train()
    for _ in range(updates):
        batch = sample_batches(run.agent, run.replay, a.batch_size, a.seq_len, run.rng)
        run.losses = world_model_update(run.agent, batch, run.wm_opt)
    run.agent.eval()


def fit_goal_prior(run: Run, states: int) -> float:
    """Distill pi(g|s) from SPUCT visit counts on ``states`` replayed observations."""
    obs = run.replay.sample_obs(states, run.rng)
    return distill_goal_prior(
        run.agent, obs, run.prior_opt, run.collect_planner, run.args.prior_epochs
    )


def collect_chunk(run: Run, bar: tqdm | None) -> None:
    """The agent in the loop (with action noise) for the next ``chunk_steps`` env steps."""
    a = run.args
    policy = NoisyAgent(run.agent, run.collect_planner, a.action_noise, run.rng)
    steps = min(a.chunk_steps, a.env_steps - run.env_steps)
    seed0 = 1_000_000 * (a.seed + 1) + 10_000 * run.chunk
    run.env_steps += collect(run, policy, steps, seed0, bar)
    run.save_state()
    save_agent(run, {})


def log_curve(run: Run, curve: LearningCurve) -> None:
    """A learning-curve row (the planner defaults) when ``eval_every`` env steps have passed."""
    curve.maybe_log(run.env_steps, run.agent)


def final_fit(run: Run) -> None:
    """Stage 3: ``final_updates`` on the full replay and a last prior distillation."""
    a = run.args
    if not a.final_updates:
        return
    fit_world_model(run, a.final_updates)
    prior_loss = fit_goal_prior(run, a.final_distill_states)
    run.log(
        {
            "chunk": "final",
            "updates": a.final_updates,
            "prior_loss": round(prior_loss, 4),
            **{k: round(v, 4) for k, v in run.losses.items()},
        }
    )


def final_evaluation(run: Run) -> dict[str, Any]:
    """Stage 4: evaluate on the fixed seeds, save the checkpoint and ``result.json``."""
    a = run.args
    t0 = time.time()
    metrics = evaluate(
        run.agent,
        seeds=eval_seeds(a.final_eval_episodes),
        planner=run.eval_planner,
        progress=a.progress,
    )
    metrics.update(
        env_steps=run.env_steps,
        seed=a.seed,
        train_wall_s=round(t0 - run.start, 1),
        eval_wall_s=round(time.time() - t0, 1),
        wall_s=round(time.time() - run.start, 1),
        cpu_s=None if run.cpu_s is None else round(run.cpu_s, 1),
        score_source=a.score_source,
        provenance=provenance(
            train_command(a),
            train_args=asdict(a),
            model_config=run.agent.cfg.to_dict(),
            collect_planner=run.collect_planner.to_dict(),
        ),
    )
    save_agent(run, metrics)
    (run.out / "result.json").write_text(json.dumps(metrics, indent=2, default=float) + "\n")
    return metrics


def train(args: TrainArgs) -> dict[str, Any]:
    """Run (or resume) one SAMIL training run; returns the final metrics."""
    run = start_run(args)
    curve = LearningCurve(
        run.out / "curve.jsonl",
        every=args.eval_every,
        episodes=args.eval_episodes,
        planner=run.eval_planner,
    )
    curve.start = run.start
    if args.eval_every:
        curve.next_at = (run.env_steps // args.eval_every + 1) * args.eval_every
    bar = tqdm(
        total=args.env_steps,
        initial=run.env_steps,
        desc="samil env steps",
        unit="step",
        disable=not args.progress,
    )
    try:
        if run.env_steps == 0:
            explore(run, bar)
        while True:
            fit_world_model(run, args.first_updates if run.chunk == 0 else args.updates_per_chunk)
            prior_loss = fit_goal_prior(run, args.distill_states)
            run.chunk += 1
            run.log(
                {
                    "chunk": run.chunk,
                    "prior_loss": round(prior_loss, 4),
                    **{k: round(v, 4) for k, v in run.losses.items()},
                }
            )
            bar.set_postfix(nll=f"{run.losses.get('nll', 0):.3f}")
            log_curve(run, curve)
            if run.env_steps in args.snapshot_at:
                save_agent(run, {}, run.work / f"checkpoint_{run.env_steps}")
            if run.env_steps >= args.env_steps:
                break
            collect_chunk(run, bar)
    finally:
        bar.close()
        curve.close()
    final_fit(run)
    return final_evaluation(run)


def train_command(args: TrainArgs) -> str:
    """The ``scripts/train_samil.py`` command line of a run (non-default options included)."""
    cmd = (
        f"python scripts/train_samil.py --seed {args.seed} --env-steps {args.env_steps} "
        f"--score-source {args.score_source}"
    )
    if args.preset == "quick":
        cmd += " --quick"
    if args.updates_per_chunk != TrainArgs.updates_per_chunk:
        cmd += f" --updates-per-chunk {args.updates_per_chunk}"
    default_collect = TrainArgs().collect_planner
    for key, value in sorted(args.collect_planner.items()):
        if default_collect.get(key) != value:
            cmd += f" --collect-set {key}={str(value).lower()}"
    if args.prior_epochs != TrainArgs.prior_epochs:
        cmd += f" --prior-epochs {args.prior_epochs}"
    if args.final_distill_states != TrainArgs.final_distill_states:
        cmd += f" --final-distill-states {args.final_distill_states}"
    for n in args.snapshot_at:
        cmd += f" --snapshot-at {n}"
    if args.model_config.get("ensemble", 0):
        cmd += f" --ensemble {args.model_config['ensemble']}"
    return cmd


def save_agent(run: Run, metrics: dict[str, Any], path: Path | None = None) -> None:
    """Write the agent checkpoint with its manifest (metrics empty until the final evaluation)
    to ``path`` (default ``work/checkpoint``)."""
    a = run.args
    run.agent.save(
        path or run.work / "checkpoint",
        Manifest(
            name=f"samil-seed{a.seed}",
            seed=a.seed,
            env_steps=run.env_steps,
            command=train_command(a),
            training={
                "args": asdict(a),
                "planner": run.collect_planner.to_dict(),
                "score_source": a.score_source,
                "joint": run.joint_info,
            },
            values=run.values_record,
            metrics={k: v for k, v in metrics.items() if not isinstance(v, list | dict)},
            evaluation={"planner": run.eval_planner.to_dict(), "command": "final evaluation"}
            if metrics
            else {},
            notes=f"joint embedding: {run.joint_info}; score source: {a.score_source} "
            + (
                f"(ensemble of {run.agent.cfg.ensemble} world models on unobfuscated targets;"
                " the value set is applied at plan time)"
                if run.agent.is_ensemble
                else "(world-model targets: calibration 'agent', sharpness 3)"
            ),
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
