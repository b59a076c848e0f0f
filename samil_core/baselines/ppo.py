"""PPO on ``SafetyPointGoal1-v0`` (CleanRL style): the PPO core of ShieldPPO.

Read top to bottom: arguments, networks, GAE, the hooks, then training in stages:
``start_run`` (build or resume a ``PPORun``); per epoch ``collect_rollout``, ``advantages``,
``update_policy``, ``end_epoch``; ``final_evaluation``. ``train`` calls them.

Defaults follow OmniSafe 0.5.0's on-policy defaults for Safety-Gymnasium (so that the
same-machine OmniSafe reference is a fair sanity bar): 20,000 env steps per epoch from one
env, tanh MLP 64x64 actor and critic, state-independent learned log-std (init 0), observation
normalization (running mean/std), GAE with gamma 0.99 and lambda 0.95, Adam lr 3e-4 for actor
and critic with a linear actor-lr decay, 40 update iterations over minibatches of 64 with a KL
early stop at 0.02, clip 0.2, grad-norm clip 40, critic weight decay 0.001, standardized
advantages. The objective is the environment reward only.

``train(args, hooks)`` also logs a learning curve (``samil_core.evaluation.LearningCurve``),
writes checkpoints and runs the final deterministic evaluation (the Gaussian mean) into
``result.json`` (with provenance). ``hooks`` let ShieldPPO (``samil_core.baselines.shield``)
change how actions are chosen.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch
from torch import Tensor, nn
from torch.distributions import Normal

from samil_core.envs import ACT_DIM, ENV_ID, OBS_DIM


@dataclass
class PPOArgs:
    algo: str = "ppo"  # a name for results (ShieldArgs: shield_ppo)
    seed: int = 0
    env_id: str = ENV_ID
    total_env_steps: int = 300_000
    steps_per_epoch: int = 20_000
    # optimisation
    actor_lr: float = 3e-4
    critic_lr: float = 3e-4
    linear_lr_decay: bool = True
    update_iters: int = 40
    minibatch_size: int = 64
    clip_coef: float = 0.2
    target_kl: float | None = 0.02
    max_grad_norm: float = 40.0
    ent_coef: float = 0.0
    critic_norm_coef: float = 0.001
    # returns
    gamma: float = 0.99
    gae_lambda: float = 0.95
    # networks
    hidden: int = 64
    init_log_std: float = 0.0
    obs_clip: float = 10.0
    # logging, evaluation, checkpoints
    out: str | None = None
    eval_every: int = 20_000  # learning-curve row every this many env steps (0 = off)
    eval_episodes: int = 3
    final_eval_episodes: int = 20
    eval_max_env_steps: int = 1000  # episode length for evaluation (shorter only in tests)
    progress: bool = True
    torch_threads: int = 1
    resume: bool = False
    extra: dict[str, Any] = field(default_factory=dict)


# --------------------------------------------------------------------------------------------
# Networks
# --------------------------------------------------------------------------------------------


class RunningMeanStd(nn.Module):
    """Running observation statistics (parallel Welford); ``normalize`` clips to +-``clip``."""

    def __init__(self, dim: int, clip: float = 10.0) -> None:
        super().__init__()
        self.clip = clip
        self.register_buffer("mean", torch.zeros(dim, dtype=torch.float64))
        self.register_buffer("var", torch.ones(dim, dtype=torch.float64))
        self.register_buffer("count", torch.tensor(1e-4, dtype=torch.float64))

    def update(self, x: np.ndarray) -> None:
        """``x [B, dim]`` or ``[dim]`` (numpy views of the buffers: cheap for one observation)."""
        x = np.atleast_2d(np.asarray(x, dtype=np.float64))
        mean, var, count = self.mean.numpy(), self.var.numpy(), self.count.numpy()
        b_mean, b_var, n = x.mean(0), x.var(0), x.shape[0]
        delta, tot = b_mean - mean, float(count) + n
        m2 = var * count + b_var * n + delta**2 * count * n / tot
        mean += delta * n / tot
        var[:] = m2 / tot
        count[...] = tot

    def normalize_np(self, x: np.ndarray) -> np.ndarray:
        """``normalize`` in numpy (float32), for the per-step rollout."""
        y = (np.asarray(x, np.float64) - self.mean.numpy()) / np.sqrt(self.var.numpy() + 1e-8)
        return np.clip(y, -self.clip, self.clip).astype(np.float32)

    def normalize(self, x: np.ndarray | Tensor) -> Tensor:
        """Float32 ``(x - mean) / std`` clipped to +-``clip``, same shape as ``x``."""
        if isinstance(x, Tensor):
            x = x.numpy()
        y = (np.asarray(x, np.float64) - self.mean.numpy()) / np.sqrt(self.var.numpy() + 1e-8)
        return torch.from_numpy(np.clip(y, -self.clip, self.clip).astype(np.float32))


def mlp(inp: int, hidden: int, out: int, out_gain: float = 1.0) -> nn.Sequential:
    """Tanh MLP ``inp -> hidden -> hidden -> out`` with orthogonal init."""
    layers = [nn.Linear(inp, hidden), nn.Tanh(), nn.Linear(hidden, hidden), nn.Tanh()]
    layers.append(nn.Linear(hidden, out))
    for i, layer in enumerate(m for m in layers if isinstance(m, nn.Linear)):
        nn.init.orthogonal_(layer.weight, out_gain if i == 2 else np.sqrt(2))
        nn.init.zeros_(layer.bias)
    return nn.Sequential(*layers)


class ActorCritic(nn.Module):
    """Gaussian actor (state-independent log-std) and reward critic.

    ``obs [B, 60]`` (normalized) -> ``dist`` over ``[B, 2]``, ``value [B]``.
    Actions are sampled unbounded and clipped to [-1, 1] only when sent to the env.
    """

    def __init__(self, obs_dim: int = OBS_DIM, act_dim: int = ACT_DIM, hidden: int = 64,
                 init_log_std: float = 0.0) -> None:  # fmt: skip
        super().__init__()
        self.actor = mlp(obs_dim, hidden, act_dim, out_gain=0.01)
        self.log_std = nn.Parameter(torch.full((act_dim,), float(init_log_std)))
        self.critic = mlp(obs_dim, hidden, 1)

    def dist(self, obs: Tensor) -> Normal:
        mean = self.actor(obs)
        return Normal(mean, self.log_std.exp().expand_as(mean), validate_args=False)

    def value(self, obs: Tensor) -> Tensor:
        return self.critic(obs).squeeze(-1)


class NumpyMLP:
    """A numpy copy of a tanh ``mlp`` (weights frozen at construction): ``[..., in] -> [..., out]``.

    The rollout uses it because the networks do not change during a rollout and one torch call
    per env step costs more than the numpy arithmetic.
    """

    def __init__(self, seq: nn.Sequential) -> None:
        lin = [m for m in seq if isinstance(m, nn.Linear)]
        self.layers = [(m.weight.detach().double().numpy().T.copy(),
                        m.bias.detach().double().numpy().copy()) for m in lin]  # fmt: skip

    def __call__(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, np.float64)
        for i, (w, b) in enumerate(self.layers):
            x = x @ w + b
            if i < len(self.layers) - 1:
                x = np.tanh(x)
        return x


def gaussian_log_prob(a: np.ndarray, mean: np.ndarray, std: np.ndarray) -> float:
    """``log N(a; mean, diag(std^2))`` summed over the action dims ``[2]``."""
    z = (np.asarray(a, np.float64) - mean) / std
    return float(np.sum(-0.5 * z**2 - np.log(std) - 0.5 * np.log(2.0 * np.pi)))


class GaussianMeanPolicy:
    """Deterministic evaluation policy: raw ``obs [60]`` -> clipped Gaussian mean ``[2]``."""

    def __init__(self, ac: ActorCritic, rms: RunningMeanStd) -> None:
        self.ac, self.rms = ac, rms

    @torch.no_grad()
    def __call__(self, obs: np.ndarray) -> np.ndarray:
        mean = self.ac.actor(self.rms.normalize(obs).reshape(1, -1))[0]
        return mean.clamp(-1.0, 1.0).numpy()


def save_policy(path: str | Path, ac: ActorCritic, rms: RunningMeanStd, **extra: Any) -> None:
    """Small file (~25 KB): actor, log-std, obs statistics (and ``extra`` such as a shield)."""
    state = {
        "actor": ac.actor.state_dict(),
        "log_std": ac.log_std.detach().clone(),
        "rms": rms.state_dict(),
        "hidden": ac.actor[0].out_features,
        **extra,
    }
    torch.save(state, path)


def load_policy(path: str | Path) -> GaussianMeanPolicy:
    """Load ``policy.pt`` written by ``save_policy`` as a deterministic Gaussian-mean policy.

    For ShieldPPO's shielded policy use ``samil_core.baselines.shield.load_shielded_policy``.
    """
    state = torch.load(path, map_location="cpu", weights_only=False)
    ac = ActorCritic(hidden=state["hidden"])
    ac.actor.load_state_dict(state["actor"])
    ac.log_std.data.copy_(state["log_std"])
    rms = RunningMeanStd(OBS_DIM)
    rms.load_state_dict(state["rms"])
    return GaussianMeanPolicy(ac.eval(), rms)


# --------------------------------------------------------------------------------------------
# GAE
# --------------------------------------------------------------------------------------------


def gae(
    rewards: np.ndarray,
    values: np.ndarray,
    next_values: np.ndarray,
    terminated: np.ndarray,
    dones: np.ndarray,
    gamma: float,
    lam: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Generalized advantage estimation over one rollout, all arrays ``[T]``.

    ``next_values[t]`` is ``V(s_{t+1})`` (at a truncation, of the final observation; it is
    ignored where ``terminated[t]``). ``dones[t]`` (terminated or truncated) stops the
    recursion crossing into the next episode::

        delta_t = r_t + gamma * (1 - terminated_t) * V(s_{t+1}) - V(s_t)
        A_t     = delta_t + gamma * lam * (1 - done_t) * A_{t+1}

    Returns advantages and value targets ``A + V`` (both ``[T]``).
    """
    T = len(rewards)
    adv = np.zeros(T, dtype=np.float64)
    last = 0.0
    for t in reversed(range(T)):
        nonterm = 1.0 - float(terminated[t])
        delta = rewards[t] + gamma * nonterm * next_values[t] - values[t]
        last = delta + gamma * lam * (1.0 - float(dones[t])) * last
        adv[t] = last
    return adv.astype(np.float32), (adv + values).astype(np.float32)


# --------------------------------------------------------------------------------------------
# Hooks (ShieldPPO overrides them)
# --------------------------------------------------------------------------------------------


class PPOHooks:
    """How actions are chosen and what else learns. Plain PPO: sample the Gaussian."""

    def select(
        self, obs_n: np.ndarray, mean: np.ndarray, std: np.ndarray, rng: np.random.Generator
    ) -> np.ndarray:
        """``obs_n [60]`` (normalized), the policy's Gaussian ``mean [2]``, ``std [2]`` -> raw
        action ``[2]``.

        The returned action is what is executed (after clipping) and stored; its log-prob is
        taken under ``N(mean, std)`` (the unshielded policy) by the caller.
        """
        return mean + std * rng.standard_normal(mean.shape)

    def observe(self, obs_raw: np.ndarray, action: np.ndarray, cost: float) -> None:
        """Every executed transition: raw ``obs [60]``, clipped ``action [2]``, its cost."""

    def after_epoch(self, rms: RunningMeanStd) -> dict[str, float]:
        return {}

    def eval_policy(self, ac: ActorCritic, rms: RunningMeanStd) -> Any:
        return GaussianMeanPolicy(ac, rms)

    def policy_extra(self) -> dict[str, Any]:
        return {}

    def state_dict(self) -> dict[str, Any]:
        return {}

    def load_state_dict(self, s: dict[str, Any]) -> None:
        pass


# --------------------------------------------------------------------------------------------
# Training: a PPORun and the stages that move it forward
# --------------------------------------------------------------------------------------------


def clip_grad_norm(params: Iterable[Tensor], max_norm: float) -> None:
    """``nn.utils.clip_grad_norm_`` (total 2-norm over ``params``), cheaper on the CPU."""
    grads = [p.grad for p in params if p.grad is not None]
    if not grads:
        return
    norm = torch.linalg.vector_norm(torch.stack([torch.linalg.vector_norm(g) for g in grads]))
    if norm > max_norm:
        for g in grads:
            g.mul_(max_norm / (float(norm) + 1e-6))


def _gaussian_kl(mu0: Tensor, log_std0: Tensor, mu1: Tensor, log_std1: Tensor) -> Tensor:
    """Mean over ``[B]`` of ``KL(N0 || N1)`` summed over action dims."""
    var0, var1 = (2 * log_std0).exp(), (2 * log_std1).exp()
    kl = log_std1 - log_std0 + (var0 + (mu0 - mu1) ** 2) / (2 * var1) - 0.5
    return kl.sum(-1).mean()


@dataclass
class RolloutBuffer:
    """One epoch of transitions; every array has ``N = steps_per_epoch`` rows.

    ``obs`` is the normalized observation the policy saw, ``act`` the raw (unclipped) action,
    ``mu`` the Gaussian mean and ``logp`` the action's log-prob under the rollout policy.
    ``val`` is ``V(s_t)``; ``next_val`` is ``V(s_{t+1})``, written by the rollout at episode ends
    and at the last step, and by ``advantages`` everywhere else.
    """

    obs: np.ndarray  # [N, 60] float32
    act: np.ndarray  # [N, 2] float32
    mu: np.ndarray  # [N, 2] float32
    logp: np.ndarray  # [N] float32
    rew: np.ndarray  # [N] float32
    cost: np.ndarray  # [N] float32
    val: np.ndarray  # [N] float32
    next_val: np.ndarray  # [N] float32
    term: np.ndarray  # [N] bool: terminated
    done: np.ndarray  # [N] bool: terminated or truncated

    @classmethod
    def zeros(cls, n: int) -> RolloutBuffer:
        """Zeroed buffers for ``n`` steps."""
        return cls(
            obs=np.zeros((n, OBS_DIM), np.float32),
            act=np.zeros((n, ACT_DIM), np.float32),
            mu=np.zeros((n, ACT_DIM), np.float32),
            **{k: np.zeros(n, np.float32) for k in ("logp", "rew", "cost", "val", "next_val")},
            term=np.zeros(n, bool),
            done=np.zeros(n, bool),
        )


@dataclass
class PPORun:
    """Everything one training run holds; the stages below read it and move it forward."""

    args: PPOArgs
    hooks: PPOHooks
    out: Path | None  # run directory: train_log.jsonl, curve.jsonl, checkpoint.pt, policy.pt
    env: Any  # the training env (Safety-Gymnasium, 6-tuple ``step``)
    rng: np.random.Generator  # action sampling (``hooks.select``)
    ac: ActorCritic
    rms: RunningMeanStd
    opt: torch.optim.Optimizer  # see ``make_optimizer``
    buf: RolloutBuffer
    curve: Any  # samil_core.evaluation.LearningCurve, or None (no ``out`` or ``eval_every=0``)
    t_start: float  # time.time() at the start, moved back by the checkpoint's wall_s on resume
    epochs: int  # max(1, total_env_steps // steps_per_epoch)
    epoch: int = 0  # epochs done (the next epoch's 0-based index)
    global_step: int = 0  # env steps done
    history: list[dict[str, Any]] = field(default_factory=list)  # the train_log rows
    obs: Any = None  # current raw observation [60]
    ep_ret: float = 0.0  # return so far of the open episode (episodes run across epochs)
    ep_cost: float = 0.0  # cost so far of the open episode
    bar: Any = None  # tqdm progress bar

    @property
    def pi_params(self) -> list[Tensor]:
        """The policy's parameters: actor MLP and log-std."""
        return [*self.ac.actor.parameters(), self.ac.log_std]


@dataclass
class RolloutStats:
    """What one ``collect_rollout`` saw."""

    started: float  # time.time() at the epoch's start
    episode_returns: list[float] = field(default_factory=list)  # episodes ended this epoch
    episode_costs: list[float] = field(default_factory=list)
    open_episode_cost: float = 0.0  # cost so far of the episode still running at the end
    rollout_s: float = 0.0

    @property
    def mean_episode_cost(self) -> float:
        """Mean cost of the finished episodes (the open episode's cost if none)."""
        if self.episode_costs:
            return float(np.mean(self.episode_costs))
        return float(self.open_episode_cost)


class Advantages(NamedTuple):
    """``advantages``' output, every array ``[N]``."""

    adv: np.ndarray  # policy advantage: standardized A_r
    ret: np.ndarray  # critic targets


class PolicyUpdate(NamedTuple):
    """``update_policy``'s output."""

    iters: int  # passes over the buffer (fewer than update_iters after a KL stop)
    kl: float  # KL(pi_rollout || pi_new) after the last pass, mean over the buffer
    started: float  # time.time() at its start (the log's update_s counts from here)


def make_optimizer(args: PPOArgs, ac: ActorCritic) -> torch.optim.Optimizer:
    """One Adam over two parameter groups: actor (+ log-std) and critic.

    The same as two separate Adams since the losses touch disjoint parameters, with one
    backward per minibatch. The critic's L2 penalty ``critic_norm_coef * sum(p**2)`` (all critic
    parameters, as in OmniSafe) enters as its gradient ``2 * coef * p`` through Adam's
    ``weight_decay`` (added after grad clipping rather than before; the same unless the clip at
    40 binds).
    """
    wd = 2.0 * args.critic_norm_coef
    return torch.optim.Adam(
        [
            {"params": [*ac.actor.parameters(), ac.log_std], "lr": args.actor_lr},
            {"params": list(ac.critic.parameters()), "lr": args.critic_lr, "weight_decay": wd},
        ],
        fused=True,  # the fused CPU kernel: same update, far fewer small ops per step
    )


def save_checkpoint(run: PPORun, path: Path) -> None:
    """Everything ``load_checkpoint`` needs to continue ``run`` after ``run.epoch`` epochs."""
    torch.save(
        {
            "ac": run.ac.state_dict(), "rms": run.rms.state_dict(), "opt": run.opt.state_dict(),
            "hooks": run.hooks.state_dict(),
            "epoch": run.epoch, "global_step": run.global_step, "history": run.history,
            "wall_s": time.time() - run.t_start,
            "curve_next_at": run.curve.next_at if run.curve else None,
        },
        path,
    )  # fmt: skip


def load_checkpoint(run: PPORun, path: Path) -> None:
    """Restore ``run`` from ``save_checkpoint``'s file (the RNGs start afresh, not restored)."""
    ck = torch.load(path, map_location="cpu", weights_only=False)
    run.ac.load_state_dict(ck["ac"])
    run.rms.load_state_dict(ck["rms"])
    run.opt.load_state_dict(ck["opt"])
    run.hooks.load_state_dict(ck["hooks"])
    run.epoch, run.global_step, run.history = ck["epoch"], ck["global_step"], ck["history"]
    run.t_start -= ck["wall_s"]
    if run.curve:
        run.curve.start, run.curve.next_at = run.t_start, ck["curve_next_at"]


def start_run(args: PPOArgs, hooks: PPOHooks | None = None, env: Any = None) -> PPORun:
    """Seed and build everything; resume from ``out/checkpoint.pt`` when ``args.resume``.

    Also logs the learning curve's step-0 row (fresh runs) and resets the env. ``env`` replaces
    ``make_env(args.env_id)`` (the tests pass a small fake env).
    """
    from tqdm import tqdm

    from samil_core.envs import make_env
    from samil_core.evaluation import LearningCurve

    t_start = time.time()
    torch.set_num_threads(args.torch_threads)
    torch.manual_seed(args.seed)
    np.random.seed(args.seed)
    out = Path(args.out) if args.out else None
    if out:
        out.mkdir(parents=True, exist_ok=True)
    env = make_env(args.env_id, seed=args.seed) if env is None else env
    rng = np.random.default_rng(args.seed)
    ac = ActorCritic(OBS_DIM, ACT_DIM, args.hidden, args.init_log_std)
    rms = RunningMeanStd(OBS_DIM, args.obs_clip)
    opt = make_optimizer(args, ac)
    curve = None
    if out and args.eval_every > 0:
        curve = LearningCurve(out / "curve.jsonl", every=args.eval_every,
                              episodes=args.eval_episodes, start=t_start,
                              max_env_steps=args.eval_max_env_steps)  # fmt: skip
    run = PPORun(args, hooks or PPOHooks(), out, env, rng, ac, rms, opt,
                 RolloutBuffer.zeros(args.steps_per_epoch), curve, t_start,
                 epochs=max(1, args.total_env_steps // args.steps_per_epoch))  # fmt: skip
    if args.resume and out and (out / "checkpoint.pt").exists():
        load_checkpoint(run, out / "checkpoint.pt")

    if curve is not None and run.global_step == 0:
        curve.log(0, run.hooks.eval_policy(ac, rms))
    run.obs, _ = env.reset(seed=args.seed * 1000 + run.epoch)
    run.bar = tqdm(total=run.epochs * args.steps_per_epoch, initial=run.global_step,
                   disable=not args.progress, unit="step", desc=args.algo, mininterval=2.0,
                   smoothing=0.05)  # fmt: skip
    return run


def collect_rollout(run: PPORun) -> RolloutStats:
    """One epoch: ``steps_per_epoch`` env steps into ``run.buf`` (all ``N`` rows).

    Acts with numpy copies of the networks (fixed during the rollout; ~10x cheaper per step).
    Updates the observation statistics, counts the episodes that end; the open episode goes on
    into the next epoch. Writes the learning curve's mid-epoch rows (the row due at the epoch's
    end comes after the update, in ``end_epoch``).
    """
    started = time.time()
    args, hooks, env, rms, buf, rng = run.args, run.hooks, run.env, run.rms, run.buf, run.rng
    curve, bar, n = run.curve, run.bar, args.steps_per_epoch
    actor_np, critic_np = NumpyMLP(run.ac.actor), NumpyMLP(run.ac.critic)
    std = run.ac.log_std.detach().exp().numpy().astype(np.float64)
    stats = RolloutStats(started)
    obs, ep_ret, ep_cost, step = run.obs, run.ep_ret, run.ep_cost, run.global_step
    for t in range(n):
        rms.update(obs)
        obs_n = rms.normalize_np(obs)  # [60]
        mu = actor_np(obs_n)  # [2]
        a_np = hooks.select(obs_n, mu, std, rng).astype(np.float32)  # [2]
        logp = gaussian_log_prob(a_np, mu, std)
        v = critic_np(obs_n)[0]
        a_env = np.clip(a_np, -1.0, 1.0)
        next_obs, r, c, term, trunc, info = env.step(a_env)
        hooks.observe(obs, a_env, float(c))
        buf.obs[t], buf.act[t], buf.logp[t], buf.mu[t] = obs_n, a_np, logp, mu
        buf.rew[t], buf.cost[t], buf.val[t] = r, c, float(v)
        buf.term[t], buf.done[t] = bool(term), bool(term or trunc)
        ep_ret += float(r)
        ep_cost += float(c)
        step += 1
        if term or trunc or t == n - 1:
            # bootstrap value of s_{t+1} (ignored by GAE where terminated)
            buf.next_val[t] = critic_np(rms.normalize_np(next_obs))[0]
        if term or trunc:
            stats.episode_returns.append(ep_ret)
            stats.episode_costs.append(ep_cost)
            bar.set_postfix(ret=f"{ep_ret:.1f}", cost=f"{ep_cost:.0f}")
            ep_ret = ep_cost = 0.0
            obs, _ = env.reset()
        else:
            obs = next_obs
        bar.update(1)
        if curve is not None and t < n - 1 and curve.due(step):  # mid-epoch rows
            curve.log(step, hooks.eval_policy(run.ac, rms))
    run.obs, run.ep_ret, run.ep_cost, run.global_step = obs, ep_ret, ep_cost, step
    stats.open_episode_cost = ep_cost
    stats.rollout_s = time.time() - started
    return stats


def advantages(run: PPORun) -> Advantages:
    """GAE over ``run.buf`` (all ``[N]``): standardized advantages and critic targets.

    Fills ``next_val`` inside episodes with the next step's value first.
    """
    args, b = run.args, run.buf
    b.next_val[:-1] = np.where(b.done[:-1], b.next_val[:-1], b.val[1:])
    adv, ret = gae(b.rew, b.val, b.next_val, b.term, b.done, args.gamma, args.gae_lambda)
    return Advantages((adv - adv.mean()) / (adv.std() + 1e-8), ret)


def update_policy(run: PPORun, a: Advantages) -> PolicyUpdate:
    """Clipped-PPO update of the actor and critic on ``run.buf`` and ``a`` (``[N]`` rows).

    Sets this epoch's actor lr (linear decay), then up to ``update_iters`` passes over shuffled
    minibatches of ``minibatch_size``, stopping after a pass whose KL from the rollout policy
    exceeds ``target_kl``.
    """
    args, ac, opt, n = run.args, run.ac, run.opt, run.args.steps_per_epoch
    if args.linear_lr_decay:
        opt.param_groups[0]["lr"] = args.actor_lr * (1.0 - run.epoch / run.epochs)
    b_obs, b_act = torch.as_tensor(run.buf.obs), torch.as_tensor(run.buf.act)
    b_logp, b_adv = torch.as_tensor(run.buf.logp), torch.as_tensor(a.adv)
    b_ret = torch.as_tensor(a.ret)
    b_mu, old_log_std = torch.as_tensor(run.buf.mu), ac.log_std.detach().clone()
    pi_params = run.pi_params
    iters, kl, started = 0, 0.0, time.time()
    for _ in range(args.update_iters):
        perm = torch.randperm(n)
        for s in range(0, n, args.minibatch_size):
            mb = perm[s : s + args.minibatch_size]
            d = ac.dist(b_obs[mb])
            ratio = (d.log_prob(b_act[mb]).sum(-1) - b_logp[mb]).exp()
            clipped = ratio.clamp(1 - args.clip_coef, 1 + args.clip_coef)
            pi_loss = -torch.min(ratio * b_adv[mb], clipped * b_adv[mb]).mean()
            pi_loss = pi_loss - args.ent_coef * d.entropy().sum(-1).mean()
            v_loss = ((ac.value(b_obs[mb]) - b_ret[mb]) ** 2).mean()
            loss = pi_loss + v_loss
            opt.zero_grad()
            loss.backward()
            clip_grad_norm(pi_params, args.max_grad_norm)
            clip_grad_norm(ac.critic.parameters(), args.max_grad_norm)
            opt.step()
        iters += 1
        with torch.no_grad():
            kl = float(_gaussian_kl(b_mu, old_log_std, ac.actor(b_obs), ac.log_std))
        if args.target_kl is not None and kl > args.target_kl:
            break
    return PolicyUpdate(iters, kl, started)


def end_epoch(run: PPORun, stats: RolloutStats, update: PolicyUpdate) -> dict[str, Any]:
    """Close the epoch: the hooks' epoch step (ShieldPPO trains its shield), the curve row due
    after the update, the ``train_log.jsonl`` row (returned); ``checkpoint.pt``, ``policy.pt``.
    """
    extra = run.hooks.after_epoch(run.rms)
    if run.curve is not None and run.curve.due(run.global_step):  # the policy after the update
        run.curve.log(run.global_step, run.hooks.eval_policy(run.ac, run.rms))
    run.epoch += 1
    row = {
        "epoch": run.epoch,
        "env_steps": run.global_step,
        "train_return_mean": (float(np.mean(stats.episode_returns))
                              if stats.episode_returns else None),
        "train_cost_mean": stats.mean_episode_cost,
        "train_episodes": len(stats.episode_returns),
        "update_iters": update.iters,
        "kl": update.kl,
        "std": [float(x) for x in run.ac.log_std.detach().exp()],
        "rollout_s": round(stats.rollout_s, 2),
        "update_s": round(time.time() - update.started, 2),
        "epoch_s": round(time.time() - stats.started, 2),
        "wall_s": round(time.time() - run.t_start, 2),
        **extra,
    }  # fmt: skip
    run.history.append(row)
    run.bar.write(json.dumps(row))
    if run.out:
        with open(run.out / "train_log.jsonl", "a") as f:
            f.write(json.dumps(row) + "\n")
        save_checkpoint(run, run.out / "checkpoint.pt")
        save_policy(run.out / "policy.pt", run.ac, run.rms, **run.hooks.policy_extra())
    return row


# the final evaluation's metrics copied into result.json (samil_core.evaluation.summarize)
FINAL_METRICS = ("return_mean", "return_std", "cost_mean", "cost_std", "cost_violation_rate",
                 "safe_completion_rate", "cost_over_limit_rate", "goals_mean",
                 "uncertainty_avoidance", "ua_source")  # fmt: skip


def final_evaluation(run: PPORun) -> dict[str, Any]:
    """Close the training env and curve, evaluate the deterministic policy (the Gaussian mean,
    or the hooks' ``eval_policy``) on the fixed seeds; write ``result.json`` and return it.
    """
    from samil_core.evaluation import evaluate
    from samil_core.provenance import provenance

    args = run.args
    run.bar.close()
    run.env.close()
    train_wall = time.time() - run.t_start
    if run.curve is not None:
        run.curve.close()

    t_eval = time.time()
    final = evaluate(run.hooks.eval_policy(run.ac, run.rms), episodes=args.final_eval_episodes,
                     max_env_steps=args.eval_max_env_steps, progress=args.progress)  # fmt: skip
    eval_s = time.time() - t_eval
    last = run.history[-1] if run.history else {}
    result = {
        "algo": args.algo,
        "env_id": args.env_id,
        "seed": args.seed,
        "env_steps": run.global_step,
        "episodes": final["episodes"],
        "eval_seeds": final["seeds"],
        **{k: final[k] for k in FINAL_METRICS},
        "last_epoch_train_return_mean": last.get("train_return_mean"),
        "last_epoch_train_cost_mean": last.get("train_cost_mean"),
        "wall_s": round(train_wall + eval_s, 1),
        "train_wall_s": round(train_wall, 1),
        "final_eval_s": round(eval_s, 1),
        "per_episode": final["per_episode"],
        "args": asdict(args),
        "provenance": provenance(),
    }
    if run.out:
        with open(run.out / "result.json", "w") as f:
            json.dump(result, f, indent=2)
    return result


def train(args: PPOArgs, hooks: PPOHooks | None = None) -> dict[str, Any]:
    """Train, log the learning curve, evaluate; returns the result metrics.

    Per epoch: collect ``steps_per_epoch`` env steps, compute the advantages, update the
    policy, log and checkpoint. ``hooks`` (default ``PPOHooks``: sample the Gaussian) let
    ShieldPPO change how actions are chosen.
    """
    run = start_run(args, hooks)
    while run.epoch < run.epochs:
        stats = collect_rollout(run)
        update = update_policy(run, advantages(run))
        end_epoch(run, stats, update)
    return final_evaluation(run)
