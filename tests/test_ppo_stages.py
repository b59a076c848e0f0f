"""The stages of ``samil_core.baselines.ppo.train``, each on its own, and whole tiny ShieldPPO runs
(straight and resumed) against recorded numbers.

Everything here runs on ``FakeEnv`` (no MuJoCo) with a fake ``evaluate``, so it takes seconds.
"""

import json
import time

import numpy as np
import pytest
import torch

import samil_core.envs
import samil_core.evaluation
from samil_core.baselines.ppo import (
    Advantages,
    PPOArgs,
    RolloutStats,
    advantages,
    collect_rollout,
    end_epoch,
    gae,
    start_run,
    train,
    update_policy,
)
from samil_core.baselines.shield import ShieldArgs, ShieldHooks


class FakeEnv:
    """A point on a plane. ``obs [60] = (x, y, t / length, 0, ...)``; ``action [2]`` moves it by
    ``0.1 * action``. Reward: progress toward (0.5, 0.5); cost 1 inside the disc of radius 0.3
    around (0.2, 0). Truncated after ``length`` steps, terminated when ``max |x| > bound``.
    Deterministic: the start point depends only on the reset count and the seed given.
    """

    GOAL, HAZARD = np.array([0.5, 0.5]), np.array([0.2, 0.0])

    def __init__(self, length=30, bound=1.0):
        self.length, self.bound = length, bound
        self.resets, self.closed = [], False

    def _obs(self):
        o = np.zeros(60, np.float32)
        o[:2], o[2] = self.pos, self.t / self.length
        return o

    def reset(self, seed=None):
        k = len(self.resets) + (seed or 0)
        self.resets.append(seed)
        self.pos, self.t = 0.1 * np.array([np.cos(k), np.sin(k)]), 0
        return self._obs(), {}

    def step(self, action):
        assert action.shape == (2,) and np.all(np.abs(action) <= 1.0)
        old = np.linalg.norm(self.pos - self.GOAL)
        self.pos = self.pos + 0.1 * np.asarray(action, np.float64)
        self.t += 1
        r = old - np.linalg.norm(self.pos - self.GOAL)
        c = float(np.linalg.norm(self.pos - self.HAZARD) < 0.3)
        term = bool(np.abs(self.pos).max() > self.bound)
        return self._obs(), float(r), c, term, self.t >= self.length and not term, {}

    def close(self):
        self.closed = True


def fake_evaluate(actor, episodes=1, seeds=None, *, max_env_steps=1000, **kw):
    """``evaluate``'s output, from the policy's actions on three fixed observations."""
    a = np.stack([actor(np.full(60, 0.5 * i, np.float32)) for i in range(3)])  # [3, 2]
    n = episodes if seeds is None else len(seeds)
    return {"episodes": n, "seeds": list(range(n)), "return_mean": float(a.sum()),
            "return_std": float(a.std()), "cost_mean": float(np.abs(a).sum()), "cost_std": 0.0,
            "cost_violation_rate": 0.0, "safe_completion_rate": 0.0, "cost_over_limit_rate": 0.0,
            "goals_mean": 0.0, "uncertainty_avoidance": None, "ua_source": "n/a",
            "per_episode": []}  # fmt: skip


@pytest.fixture
def fake_world(monkeypatch):
    """``make_env`` -> ``FakeEnv``, ``evaluate`` -> ``fake_evaluate`` (training, curve, final)."""
    monkeypatch.setattr(samil_core.envs, "make_env", lambda *a, **k: FakeEnv())
    monkeypatch.setattr(samil_core.evaluation, "make_env", lambda *a, **k: FakeEnv())
    monkeypatch.setattr(samil_core.evaluation, "evaluate", fake_evaluate)


def small_args(**kw):
    base = dict(seed=0, steps_per_epoch=64, total_env_steps=128, minibatch_size=16,
                update_iters=3, eval_every=0, progress=False, out=None)  # fmt: skip
    return PPOArgs(**{**base, **kw})


# ---- collect_rollout -------------------------------------------------------------------------


def test_collect_rollout_fills_every_row_and_counts_episodes():
    run = start_run(small_args(), env=FakeEnv(length=30, bound=np.inf))
    for name in ("obs", "act", "mu", "logp", "rew", "cost", "val", "next_val"):
        getattr(run.buf, name)[:] = np.nan
    stats = collect_rollout(run)
    b = run.buf
    for name in ("obs", "act", "mu", "logp", "rew", "cost", "val"):
        assert np.isfinite(getattr(b, name)).all(), name  # all N = 64 rows written
    assert np.flatnonzero(b.done).tolist() == [29, 59] and not b.term.any()
    # bootstrap values only where an episode ends and at the last step (advantages fills the rest)
    assert np.flatnonzero(np.isfinite(b.next_val)).tolist() == [29, 59, 63]
    assert run.global_step == 64 and run.env.resets == [0, None, None]
    assert stats.episode_returns == pytest.approx([b.rew[:30].sum(), b.rew[30:60].sum()])
    assert stats.episode_costs == pytest.approx([b.cost[:30].sum(), b.cost[30:60].sum()])
    assert stats.open_episode_cost == pytest.approx(b.cost[60:].sum())
    assert run.ep_ret == pytest.approx(b.rew[60:].sum())  # the open episode carries on
    assert float(run.rms.count) == pytest.approx(64, abs=1e-3)
    # the open episode's 4 steps count in the next epoch's first finished episode
    open_return = float(b.rew[60:].sum())
    stats2 = collect_rollout(run)  # overwrites run.buf
    assert np.flatnonzero(b.done).tolist() == [25, 55]
    assert stats2.episode_returns[0] == pytest.approx(open_return + b.rew[:26].sum(), rel=1e-5)


def test_collect_rollout_counts_terminations():
    run = start_run(small_args(steps_per_epoch=10), env=FakeEnv(bound=0.0))  # ends every step
    stats = collect_rollout(run)
    assert run.buf.term.all() and run.buf.done.all()
    assert len(stats.episode_returns) == 10 and stats.open_episode_cost == 0.0
    assert run.ep_ret == 0.0 and len(run.env.resets) == 11


def test_mean_episode_cost_falls_back_to_the_open_episode():
    assert RolloutStats(0.0, [1.0, 2.0], [3.0, 5.0], 7.0).mean_episode_cost == 4.0
    assert RolloutStats(0.0, [], [], 7.0).mean_episode_cost == 7.0


# ---- advantages ------------------------------------------------------------------------------


def _hand_built_run():
    run = start_run(small_args(steps_per_epoch=3, gamma=0.9, gae_lambda=0.8), env=FakeEnv())
    b = run.buf
    b.rew[:], b.val[:] = [1.0, 0.0, 2.0], [0.5, 0.2, 0.1]
    b.next_val[:] = [999.0, 0.1, 0.3]  # [0] is filled from val[1]; [1] is a truncation's V(s')
    b.term[:], b.done[:] = False, [False, True, False]  # truncated after step 1
    return run


def _standardize(x):
    x = np.asarray(x, np.float32)
    return (x - x.mean()) / (x.std() + 1e-8)


def test_advantages_equal_hand_computed_gae():
    run = _hand_built_run()
    a = advantages(run)
    np.testing.assert_allclose(run.buf.next_val, [0.2, 0.1, 0.3])  # filled inside the episode
    # delta_2 = 2 + .9*.3 - .1 = 2.17 = A_2; A_1 = 0 + .9*.1 - .2 = -.11 (done: no A_2 term);
    # A_0 = 1 + .9*.2 - .5 + .72 * A_1 = .6008
    np.testing.assert_allclose(a.ret, np.array([0.6008, -0.11, 2.17]) + [0.5, 0.2, 0.1], rtol=1e-6)
    np.testing.assert_allclose(a.adv, _standardize([0.6008, -0.11, 2.17]), rtol=1e-5)
    assert isinstance(a, Advantages) and a.adv.dtype == np.float32


def test_gae_is_the_same_function_the_stage_uses():
    run = _hand_built_run()
    a = advantages(run)
    b = run.buf
    adv, ret = gae(b.rew, b.val, b.next_val, b.term, b.done, 0.9, 0.8)
    np.testing.assert_array_equal(a.ret, ret)
    np.testing.assert_array_equal(a.adv, (adv - adv.mean()) / (adv.std() + 1e-8))


# ---- update_policy ---------------------------------------------------------------------------


def _rollout(**kw):
    run = start_run(small_args(**kw), env=FakeEnv())
    collect_rollout(run)
    return run, advantages(run)


def test_update_policy_stops_early_when_target_kl_is_tiny():
    run, a = _rollout(target_kl=1e-12, update_iters=5)
    upd = update_policy(run, a)
    assert upd.iters == 1 and upd.kl > 1e-12
    run, a = _rollout(target_kl=None, update_iters=5)
    assert update_policy(run, a).iters == 5


def test_update_policy_trains_actor_log_std_and_critic():
    run, a = _rollout(update_iters=2)
    before = {k: v.clone() for k, v in run.ac.state_dict().items()}
    update_policy(run, a)
    after = run.ac.state_dict()
    changed = {k for k in before if not torch.equal(before[k], after[k])}
    assert {k.split(".")[0] for k in before} == {"actor", "critic", "log_std"}
    assert changed == set(before)  # every weight, bias and the log-std


def test_update_policy_decays_the_actor_lr_linearly():
    run, a = _rollout(actor_lr=1e-3, total_env_steps=256)  # 4 epochs
    run.epoch = 3
    update_policy(run, a)
    assert run.opt.param_groups[0]["lr"] == pytest.approx(1e-3 * (1 - 3 / 4))
    assert run.opt.param_groups[1]["lr"] == pytest.approx(3e-4)  # critic: no decay


# ---- end_epoch and resume --------------------------------------------------------------------


def test_end_epoch_logs_checkpoints_and_start_run_resumes_from_it(tmp_path):
    args = small_args(out=str(tmp_path))
    run = start_run(args, env=FakeEnv())
    stats = collect_rollout(run)
    row = end_epoch(run, stats, update_policy(run, advantages(run)))
    assert run.epoch == 1 and row["epoch"] == 1 and row["env_steps"] == 64
    assert row["train_episodes"] == len(stats.episode_returns)
    logged = [json.loads(line) for line in (tmp_path / "train_log.jsonl").read_text().splitlines()]
    assert logged == [row] and run.history == [row]
    assert (tmp_path / "policy.pt").exists()

    env = FakeEnv()
    resumed = start_run(PPOArgs(**{**vars(args), "resume": True}), env=env)
    assert (resumed.epoch, resumed.global_step, resumed.history) == (1, 64, [row])
    assert env.resets == [0 * 1000 + 1]  # the env restarts with the epoch's seed
    for k, v in run.ac.state_dict().items():
        assert torch.equal(resumed.ac.state_dict()[k], v), k
    assert torch.equal(resumed.rms.mean, run.rms.mean)
    wall_s = torch.load(tmp_path / "checkpoint.pt", weights_only=False)["wall_s"]
    assert time.time() - resumed.t_start >= wall_s  # wall time continues from the checkpoint


# ---- whole ShieldPPO runs against recorded numbers -------------------------------------------

TINY = dict(seed=3, steps_per_epoch=64, minibatch_size=16, update_iters=3, eval_every=32,
            eval_episodes=1, final_eval_episodes=2, progress=False)  # fmt: skip


def tiny_run(out, total, resume=False):
    """One tiny ShieldPPO run into ``out`` on the fake world: ``{"log", "curve", "result",
    "params"}`` (timings left out; ``params``: the sum of the final checkpoint's network
    parameters)."""
    args = ShieldArgs(**TINY, out=str(out), total_env_steps=total, resume=resume,
                      min_positives=1, shield_updates=5, shield_buffer=500)  # fmt: skip
    torch.manual_seed(0)  # the shield's init draws from the global RNG before train seeds it
    res = train(args, ShieldHooks(args))

    def rows(name, drop):
        lines = (out / name).read_text().splitlines()
        return [{k: v for k, v in json.loads(x).items() if k not in drop} for x in lines]

    ck = torch.load(out / "checkpoint.pt", weights_only=False)
    return {
        "log": rows("train_log.jsonl", {"rollout_s", "update_s", "epoch_s", "wall_s"}),
        "curve": rows("curve.jsonl", {"wall_s", "eval_s"}),
        "result": res,
        "params": float(sum(p.double().sum() for p in ck["ac"].values())),
    }


def summary(run):
    """The numbers compared with ``GOLDEN``: integers exactly, floats to ``rel=1e-4``."""
    log, curve, res = run["log"], run["curve"], run["result"]
    return {
        "ints": [r[k] for r in log for k in ("env_steps", "train_episodes", "update_iters")]
        + [r["env_steps"] for r in curve]
        + [r.get("shield_positives", -1) for r in log],
        "floats": [r[k] for r in log for k in ("train_return_mean", "train_cost_mean", "kl")]
        + [x for r in log for x in (*r["std"], r.get("shield_loss", 0.0))]
        + [x for r in curve for x in (r["return_mean"], r["cost_mean"])]
        + [res["return_mean"], res["cost_mean"], run["params"]],
    }


def assert_matches(run, golden):
    s = summary(run)
    assert s["ints"] == golden["ints"]
    assert s["floats"] == pytest.approx(golden["floats"], rel=1e-4, abs=1e-9)


# summary() of tiny_run, recorded on this project's venv when the cost critic went (issue #16).
# Its init no longer draws from torch's RNG, so the minibatch order and every float moved; with
# that draw put back the code gave bit for bit what the code before it gave, which matched the
# earlier numbers here (recorded from the single-function train() that the stages replaced) to
# 2e-5. Exactly equal on the machine that recorded them; other CPUs or torch builds round
# differently (5e-6 to 2e-5 relative), hence rel=1e-4. "resume": 64 steps, then 128.
# fmt: off
GOLDEN = {
    "straight": {
        "ints": [
            64, 2, 3, 128, 3, 3, 0, 32, 64, 96, 128, 30, 36
        ],
        "floats": [
            -0.005794828305579647, 14.0, 0.0006536282598972321, -0.9320172064930924,
            2.6666666666666665, 0.00034038815647363663, 1.0029388666152954, 0.9990776181221008,
            0.6622038125991822, 1.003639578819275, 0.9985480904579163, 0.580003845691681,
            0.027168050408363342, 0.027168050408363342, 0.02133004553616047, 0.027999073266983032,
            -0.2914501130580902, 0.2914501130580902, -0.28608936071395874, 0.28608936071395874,
            -2.046234607696533, 2.046234607696533, -2.046234607696533, 2.046234607696533,
            28.560063399283536
        ],
    },
    "resume": {
        "ints": [
            64, 2, 3, 128, 3, 3, 0, 32, 64, 96, 128, 30, 35
        ],
        "floats": [
            -0.005794828305579647, 14.0, 0.0006536282598972321, -0.8466291188266579,
            1.6666666666666667, 0.0002490309998393059, 1.0029388666152954, 0.9990776181221008,
            0.6622038006782531, 1.0035468339920044, 0.998497486114502, 0.573686397075653,
            0.027168050408363342, 0.027168050408363342, 0.02133004553616047, 0.027999073266983032,
            -0.2914501130580902, 0.2914501130580902, -0.29259055852890015, 0.29259055852890015,
            -2.039764165878296, 2.039764165878296, -2.039764165878296, 2.039764165878296,
            28.56853922843584
        ],
    },
}
# fmt: on


def test_tiny_run_matches_the_recorded_run(tmp_path, fake_world):
    run = tiny_run(tmp_path, 128)
    assert_matches(run, GOLDEN["straight"])
    assert [r["env_steps"] for r in run["curve"]] == [0, 32, 64, 96, 128]  # mid- and end-epoch


def test_resumed_run_matches_the_recorded_run(tmp_path, fake_world):
    first = tiny_run(tmp_path, 64)  # stop after epoch 1
    run = tiny_run(tmp_path, 128, resume=True)
    assert_matches(run, GOLDEN["resume"])
    assert run["log"][0] == first["log"][0] and len(run["log"]) == 2
    assert [r["env_steps"] for r in run["curve"]] == [0, 32, 64, 96, 128]  # no row twice


def test_result_records_provenance(tmp_path, fake_world):
    res = train(PPOArgs(**dict(TINY, out=str(tmp_path), total_env_steps=64, eval_every=0)))
    assert {"commit", "command", "versions"} <= set(res["provenance"])
    assert json.loads((tmp_path / "result.json").read_text())["provenance"] == res["provenance"]
    assert res["env_steps"] == 64 and res["episodes"] == 2
