"""The stages of ``samil_core.baselines.ppo.train``, each on its own, and whole tiny runs (straight
and resumed) against numbers recorded from the single-function ``train`` they replaced.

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
    Lagrange,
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
    run = start_run(small_args(use_lagrangian=True), env=FakeEnv(length=30, bound=np.inf))
    for name in ("obs", "act", "mu", "logp", "rew", "cost", "val", "cval", "next_val"):
        getattr(run.buf, name)[:] = np.nan
    stats = collect_rollout(run)
    b = run.buf
    for name in ("obs", "act", "mu", "logp", "rew", "cost", "val", "cval"):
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


def _hand_built_run(**kw):
    run = start_run(small_args(steps_per_epoch=3, gamma=0.9, gae_lambda=0.8, cost_gamma=0.5,
                               cost_gae_lambda=1.0, **kw), env=FakeEnv())  # fmt: skip
    b = run.buf
    b.rew[:], b.val[:] = [1.0, 0.0, 2.0], [0.5, 0.2, 0.1]
    b.next_val[:] = [999.0, 0.1, 0.3]  # [0] is filled from val[1]; [1] is a truncation's V(s')
    b.cost[:], b.cval[:], b.next_cval[:] = [0.0, 1.0, 0.0], 0.0, [999.0, 0.0, 0.0]
    b.term[:], b.done[:] = False, [False, True, False]  # truncated after step 1
    return run


def _standardize(x):
    x = np.asarray(x, np.float32)
    return (x - x.mean()) / (x.std() + 1e-8)


def test_advantages_equal_hand_computed_gae():
    run = _hand_built_run()
    a = advantages(run, RolloutStats(0.0, [], [3.0], 0.0))
    np.testing.assert_allclose(run.buf.next_val, [0.2, 0.1, 0.3])  # filled inside the episode
    # delta_2 = 2 + .9*.3 - .1 = 2.17 = A_2; A_1 = 0 + .9*.1 - .2 = -.11 (done: no A_2 term);
    # A_0 = 1 + .9*.2 - .5 + .72 * A_1 = .6008
    np.testing.assert_allclose(a.ret, np.array([0.6008, -0.11, 2.17]) + [0.5, 0.2, 0.1], rtol=1e-6)
    np.testing.assert_allclose(a.adv, _standardize([0.6008, -0.11, 2.17]), rtol=1e-5)
    # cost, gamma .5, lambda 1: A_c = [.5 * 1, 1, 0], centered
    np.testing.assert_allclose(a.cret, [0.5, 1.0, 0.0], atol=1e-7)
    np.testing.assert_allclose(a.cadv, [0.0, 0.5, -0.5], atol=1e-7)
    assert a.lam == pytest.approx(0.001) and run.lagrange.value == a.lam  # PPO: no update


def test_advantages_step_the_multiplier_and_combine_for_ppo_lagrangian():
    run = _hand_built_run(use_lagrangian=True, cost_limit=1.0, lagrangian_init=0.5, lambda_lr=0.1)
    a = advantages(run, RolloutStats(0.0, [0.0, 0.0], [3.0, 5.0], 100.0))
    ref = Lagrange(1.0, 0.5, 0.1)
    assert a.lam == ref.update(4.0) and a.lam == pytest.approx(0.6)  # J_c = 4 > 1: rises
    np.testing.assert_allclose(a.adv, (_standardize([0.6008, -0.11, 2.17]) - 0.6 * a.cadv) / 1.6,
                               rtol=1e-5)  # fmt: skip
    assert isinstance(a, Advantages) and a.adv.dtype == np.float32


def test_gae_is_the_same_function_the_stage_uses():
    run = _hand_built_run()
    a = advantages(run, RolloutStats(0.0))
    b = run.buf
    adv, ret = gae(b.rew, b.val, b.next_val, b.term, b.done, 0.9, 0.8)
    np.testing.assert_array_equal(a.ret, ret)
    np.testing.assert_array_equal(a.adv, (adv - adv.mean()) / (adv.std() + 1e-8))


# ---- update_policy ---------------------------------------------------------------------------


def _rollout(**kw):
    run = start_run(small_args(**kw), env=FakeEnv())
    return run, advantages(run, collect_rollout(run))


def test_update_policy_stops_early_when_target_kl_is_tiny():
    run, a = _rollout(target_kl=1e-12, update_iters=5)
    upd = update_policy(run, a)
    assert upd.iters == 1 and upd.kl > 1e-12
    run, a = _rollout(target_kl=None, update_iters=5)
    assert update_policy(run, a).iters == 5


def test_update_policy_trains_actor_and_critic_but_cost_critic_only_for_lagrangian():
    for lagrangian in (False, True):
        run, a = _rollout(use_lagrangian=lagrangian, update_iters=2)
        before = {k: v.clone() for k, v in run.ac.state_dict().items()}
        update_policy(run, a)
        after = run.ac.state_dict()
        changed = {k.split(".")[0] for k in before if not torch.equal(before[k], after[k])}
        want = {"actor", "critic", "log_std"} | ({"cost_critic"} if lagrangian else set())
        assert changed == want


def test_update_policy_decays_the_actor_lr_linearly():
    run, a = _rollout(actor_lr=1e-3, total_env_steps=256)  # 4 epochs
    run.epoch = 3
    update_policy(run, a)
    assert run.opt.param_groups[0]["lr"] == pytest.approx(1e-3 * (1 - 3 / 4))
    assert run.opt.param_groups[1]["lr"] == pytest.approx(3e-4)  # critics: no decay


# ---- end_epoch and resume --------------------------------------------------------------------


def test_end_epoch_logs_checkpoints_and_start_run_resumes_from_it(tmp_path):
    args = small_args(use_lagrangian=True, out=str(tmp_path))
    run = start_run(args, env=FakeEnv())
    stats = collect_rollout(run)
    a = advantages(run, stats)
    row = end_epoch(run, stats, a, update_policy(run, a))
    assert run.epoch == 1 and row["epoch"] == 1 and row["env_steps"] == 64
    assert row["lagrange"] == a.lam and row["train_episodes"] == len(stats.episode_returns)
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
    assert resumed.lagrange.value == run.lagrange.value
    wall_s = torch.load(tmp_path / "checkpoint.pt", weights_only=False)["wall_s"]
    assert time.time() - resumed.t_start >= wall_s  # wall time continues from the checkpoint


# ---- whole runs against the pre-refactor train() ---------------------------------------------

TINY = dict(seed=3, steps_per_epoch=64, minibatch_size=16, update_iters=3, eval_every=32,
            eval_episodes=1, final_eval_episodes=2, progress=False)  # fmt: skip


def tiny_run(out, algo, total, resume=False, train_fn=train):
    """One tiny run into ``out`` on the fake world: ``{"log", "curve", "result", "params"}``
    (timings left out; ``params``: the sum of the final checkpoint's network parameters)."""
    kw = dict(TINY, out=str(out), total_env_steps=total, resume=resume)
    if algo == "shield_ppo":
        args = ShieldArgs(**kw, min_positives=1, shield_updates=5, shield_buffer=500)
        torch.manual_seed(0)  # the shield's init draws from the global RNG before train seeds it
        res = train_fn(args, ShieldHooks(args))
    else:
        args = PPOArgs(algo=algo, use_lagrangian=algo == "ppo_lagrangian", cost_limit=5.0, **kw)
        res = train_fn(args)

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
        + [x for r in log for x in (r["lagrange"], *r["std"], r.get("shield_loss", 0.0))]
        + [x for r in curve for x in (r["return_mean"], r["cost_mean"], r["lagrange"])]
        + [res["return_mean"], res["cost_mean"], res["final_lagrange"] or 0.0, run["params"]],
    }


def assert_matches(run, golden):
    s = summary(run)
    assert s["ints"] == golden["ints"]
    assert s["floats"] == pytest.approx(golden["floats"], rel=1e-4, abs=1e-9)


# summary() of tiny_run with the single-function train() that the stages replaced, recorded on
# this project's venv (exactly equal there; other CPUs or torch builds round differently: 5e-6
# relative on a fresh machine of the same kind, hence rel=1e-4). "resume": 64 steps, then 128.
# fmt: off
GOLDEN = {
    "ppo/straight": {
        "ints": [
            64, 2, 3, 128, 2, 3, 0, 32, 64, 96, 128, -1, -1
        ],
        "floats": [
            -0.005794833619703121, 14.0, 0.0005675414577126503, -0.07878496835702353, 15.0,
            0.00011813454329967499, 0.0010000000474974513, 1.0030325651168823, 0.9994812607765198,
            0.0, 0.0010000000474974513, 1.0039362907409668, 0.9993000626564026, 0.0,
            0.02716803178191185, 0.02716803178191185, 0.0010000000474974513, 0.021330002695322037,
            0.02799903228878975, 0.0010000000474974513, -0.021123899146914482, 0.04654781520366669,
            0.0010000000474974513, -0.013844108209013939, 0.04073452576994896,
            0.0010000000474974513, -0.004234161227941513, 0.02668842114508152,
            0.0010000000474974513, -0.004234161227941513, 0.02668842114508152, 0.0,
            52.86958209220393
        ],
    },
    "ppo_lagrangian/straight": {
        "ints": [
            64, 2, 3, 128, 2, 3, 0, 32, 64, 96, 128, -1, -1
        ],
        "floats": [
            -0.005794833619703121, 14.0, 0.0005888920277357101, -0.07925866530765588, 15.0,
            0.00012422166764736176, 0.03599999472498894, 1.0030077695846558, 0.9995018243789673,
            0.0, 0.07104751467704773, 1.0038224458694458, 0.9994015693664551, 0.0,
            0.02716803178191185, 0.02716803178191185, 0.0010000000474974513, 0.021330002695322037,
            0.02799903228878975, 0.0010000000474974513, -0.023730745539069176, 0.05086081847548485,
            0.03599999472498894, -0.015403053723275661, 0.04405757784843445, 0.03599999472498894,
            -0.0055618188343942165, 0.03376620635390282, 0.07104751467704773,
            -0.0055618188343942165, 0.03376620635390282, 0.07104751467704773, 52.29003254206327
        ],
    },
    "ppo_lagrangian/resume": {
        "ints": [
            64, 2, 3, 128, 2, 3, 0, 32, 64, 96, 128, -1, -1
        ],
        "floats": [
            -0.005794833619703121, 14.0, 0.0005888920277357101, -0.01789987088802064, 15.0,
            4.901271313428879e-05, 0.03599999472498894, 1.0030077695846558, 0.9995018243789673, 0.0,
            0.07104751467704773, 1.0038673877716064, 0.999180257320404, 0.0, 0.02716803178191185,
            0.02716803178191185, 0.0010000000474974513, 0.021330002695322037, 0.02799903228878975,
            0.0010000000474974513, -0.023730745539069176, 0.05086081847548485, 0.03599999472498894,
            -0.029280897229909897, 0.05768692120909691, 0.03599999472498894, -0.03226544335484505,
            0.06857433915138245, 0.07104751467704773, -0.03226544335484505, 0.06857433915138245,
            0.07104751467704773, 52.30929203650521
        ],
    },
    "shield_ppo/straight": {
        "ints": [
            64, 2, 3, 128, 3, 3, 0, 32, 64, 96, 128, 30, 36
        ],
        "floats": [
            -0.005794833619703121, 14.0, 0.0005675414577126503, -0.9386140345858419,
            2.6666666666666665, 0.00028960593044757843, 0.0010000000474974513, 1.0030325651168823,
            0.9994812607765198, 0.662203848361969, 0.0010000000474974513, 1.0037137269973755,
            0.9989246726036072, 0.5798760533332825, 0.02716803178191185, 0.02716803178191185,
            0.0010000000474974513, 0.021330002695322037, 0.02799903228878975, 0.0010000000474974513,
            -0.276584267616272, 0.27739042043685913, 0.0010000000474974513, -0.27317601442337036,
            0.27335184812545776, 0.0010000000474974513, -2.025268316268921, 2.025268316268921,
            0.0010000000474974513, -2.025268316268921, 2.025268316268921, 0.0, 52.9676058117584
        ],
    },
    "shield_ppo/resume": {
        "ints": [
            64, 2, 3, 128, 3, 3, 0, 32, 64, 96, 128, 30, 35
        ],
        "floats": [
            -0.005794833619703121, 14.0, 0.0005675414577126503, -0.8534634119070029,
            1.6666666666666667, 0.00019627436995506287, 0.0010000000474974513, 1.0030325651168823,
            0.9994812607765198, 0.662203848361969, 0.0010000000474974513, 1.0035721063613892,
            0.9988678693771362, 0.5736194133758545, 0.02716803178191185, 0.02716803178191185,
            0.0010000000474974513, 0.021330002695322037, 0.02799903228878975, 0.0010000000474974513,
            -0.276584267616272, 0.27739042043685913, 0.0010000000474974513, -0.27872559428215027,
            0.27872559428215027, 0.0010000000474974513, -2.020503520965576, 2.020503520965576,
            0.0010000000474974513, -2.020503520965576, 2.020503520965576, 0.0, 52.97333869461363
        ],
    },
}
# fmt: on


@pytest.mark.parametrize("algo", ["ppo", "ppo_lagrangian", "shield_ppo"])
def test_tiny_run_matches_the_pre_refactor_train(tmp_path, fake_world, algo):
    run = tiny_run(tmp_path, algo, 128)
    assert_matches(run, GOLDEN[f"{algo}/straight"])
    assert [r["env_steps"] for r in run["curve"]] == [0, 32, 64, 96, 128]  # mid- and end-epoch


@pytest.mark.parametrize("algo", ["ppo_lagrangian", "shield_ppo"])
def test_resumed_run_matches_the_pre_refactor_train(tmp_path, fake_world, algo):
    first = tiny_run(tmp_path, algo, 64)  # stop after epoch 1
    run = tiny_run(tmp_path, algo, 128, resume=True)
    assert_matches(run, GOLDEN[f"{algo}/resume"])
    assert run["log"][0] == first["log"][0] and len(run["log"]) == 2
    assert [r["env_steps"] for r in run["curve"]] == [0, 32, 64, 96, 128]  # no row twice


def test_result_records_provenance(tmp_path, fake_world):
    res = train(PPOArgs(**dict(TINY, out=str(tmp_path), total_env_steps=64, eval_every=0)))
    assert {"commit", "command", "versions"} <= set(res["provenance"])
    assert json.loads((tmp_path / "result.json").read_text())["provenance"] == res["provenance"]
    assert res["env_steps"] == 64 and res["episodes"] == 2
