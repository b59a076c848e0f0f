"""ShieldPPO and its PPO core: GAE, shield selection, obs statistics, tiny real runs."""

import json

import numpy as np
import pytest
import torch
from torch import nn

from samil_core.baselines import ShieldArgs, load, train
from samil_core.baselines.ppo import PPOArgs, RunningMeanStd, gae
from samil_core.baselines.shield import (
    ShieldedPolicy,
    ShieldHooks,
    choose,
    load_shielded_policy,
)

# ---- GAE ---------------------------------------------------------------------------------------

R = np.array([1.0, 0.0, 2.0])
V = np.array([0.5, 0.2, 0.1])
NV = np.array([0.2, 0.1, 0.3])  # V(s_{t+1}); NV[t] == V[t+1] inside an episode
G, LAM = 0.9, 0.8


def test_gae_hand_computed_no_boundary():
    f = np.zeros(3, bool)
    adv, ret = gae(R, V, NV, f, f, G, LAM)
    # delta_2 = 2 + .9*.3 - .1 = 2.17 ; A_2 = 2.17
    # delta_1 = 0 + .9*.1 - .2 = -.11 ; A_1 = -.11 + .72*2.17 = 1.4524
    # delta_0 = 1 + .9*.2 - .5 = .68  ; A_0 = .68 + .72*1.4524 = 1.725728
    np.testing.assert_allclose(adv, [1.725728, 1.4524, 2.17], rtol=1e-6)
    np.testing.assert_allclose(ret, adv + V, rtol=1e-6)


def test_gae_termination_cuts_bootstrap_and_recursion():
    term = np.array([False, True, False])
    adv, _ = gae(R, V, NV, term, term, G, LAM)
    # delta_1 = 0 + 0 - .2 = -.2 (no bootstrap), A_1 = -.2 (no A_2), A_0 = .68 + .72*(-.2)
    np.testing.assert_allclose(adv, [0.536, -0.2, 2.17], rtol=1e-6)


def test_gae_truncation_bootstraps_but_stops_recursion():
    term = np.zeros(3, bool)
    done = np.array([False, True, False])
    adv, _ = gae(R, V, NV, term, done, G, LAM)
    # delta_1 = -.11 (bootstraps V(final obs) = .1), A_1 = -.11, A_0 = .68 + .72*(-.11)
    np.testing.assert_allclose(adv, [0.6008, -0.11, 2.17], rtol=1e-6)


def test_gae_lambda_one_is_monte_carlo():
    f = np.zeros(3, bool)
    _, ret = gae(R, V, NV, f, f, G, 1.0)
    mc0 = 1 + G * 0 + G**2 * 2 + G**3 * 0.3
    np.testing.assert_allclose(ret[0], mc0, rtol=1e-6)


# ---- shield ------------------------------------------------------------------------------------


def test_choose_first_allowed_in_order():
    assert choose(np.array([0.9, 0.2, 0.1]), 0.5) == 1
    assert choose(np.array([0.9, 0.2, 0.1]), 0.5, order=np.array([2, 1, 0])) == 2
    assert choose(np.array([0.1, 0.2]), 0.5) == 0


def test_choose_falls_back_to_least_unsafe():
    assert choose(np.array([0.9, 0.6, 0.8]), 0.5) == 1


class FlagPositiveX(nn.Module):
    """Fake shield: P(cost) = sigmoid(20 * a_x) -> flags actions with a_x > 0."""

    def prob(self, obs_n, action):
        return torch.sigmoid(20 * action[:, 0])


class FlagAll(nn.Module):
    """Fake shield flagging every action: P = 0.75 + 0.2 tanh(a_x), least unsafe = min a_x."""

    def prob(self, obs_n, action):
        return 0.75 + 0.2 * torch.tanh(action[:, 0])


def _hooks(shield, m=16):
    h = ShieldHooks(ShieldArgs(candidates=m, shield_buffer=10))
    h.shield, h.active = shield, True
    return h


def test_shield_hooks_reject_flagged_samples():
    h = _hooks(FlagPositiveX())
    rng = np.random.default_rng(0)
    for _ in range(50):
        a = h.select(np.zeros(60, np.float32), np.zeros(2), np.ones(2), rng)
        assert a.shape == (2,)
        assert a[0] < 0  # every executed action is one the shield allows
    assert h.stats["rejected_first"] > 0 and h.stats["fallbacks"] == 0


def test_shield_hooks_fall_back_to_least_unsafe():
    h = _hooks(FlagAll(), m=8)
    a = h.select(np.zeros(60, np.float32), np.zeros(2), np.ones(2), np.random.default_rng(1))
    cands = np.random.default_rng(1).standard_normal((8, 2))
    np.testing.assert_allclose(a, cands[cands[:, 0].argmin()])
    assert h.stats["fallbacks"] == 1


def test_inactive_shield_samples_the_policy():
    h = ShieldHooks(ShieldArgs(shield_buffer=10))
    a = h.select(np.zeros(60, np.float32), np.full(2, 0.3), np.full(2, 0.1),
                 np.random.default_rng(2))  # fmt: skip
    np.testing.assert_allclose(a, 0.3 + 0.1 * np.random.default_rng(2).standard_normal(2))


def test_numpy_rollout_networks_match_torch():
    from samil_core.baselines.ppo import ActorCritic, NumpyMLP, gaussian_log_prob

    torch.manual_seed(0)
    ac = ActorCritic(init_log_std=-0.3)
    x = np.random.default_rng(0).normal(size=(5, 60)).astype(np.float32)
    with torch.no_grad():
        mu = ac.actor(torch.as_tensor(x)).numpy()
        v = ac.value(torch.as_tensor(x)).numpy()
        d = ac.dist(torch.as_tensor(x))
        a = d.sample()
        lp = d.log_prob(a).sum(-1).numpy()
    np.testing.assert_allclose(NumpyMLP(ac.actor)(x), mu, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(NumpyMLP(ac.critic)(x)[:, 0], v, rtol=1e-5, atol=1e-6)
    std = ac.log_std.detach().exp().double().numpy()
    for i in range(5):
        assert gaussian_log_prob(a[i].numpy(), mu[i], std) == pytest.approx(lp[i], rel=1e-5)


def test_shielded_eval_policy_keeps_safe_mean_and_replaces_flagged_mean():
    from samil_core.baselines.ppo import ActorCritic

    ac = ActorCritic()
    rms = RunningMeanStd(60)
    with torch.no_grad():
        ac.actor[-1].weight.zero_()
        ac.actor[-1].bias.copy_(torch.tensor([-0.5, 0.0]))  # mean (-0.5, 0): allowed
    pol = ShieldedPolicy(ac, rms, FlagPositiveX(), 0.5, 16)
    np.testing.assert_allclose(pol(np.zeros(60)), [-0.5, 0.0], atol=1e-6)
    with torch.no_grad():
        ac.actor[-1].bias.copy_(torch.tensor([0.3, 0.0]))  # mean flagged
    a = pol(np.zeros(60))
    assert a[0] < 0
    assert pol.interventions == 1


# ---- observation statistics --------------------------------------------------------------------


def test_running_mean_std_matches_numpy():
    rng = np.random.default_rng(0)
    x = rng.normal(3.0, 2.0, size=(500, 4))
    rms = RunningMeanStd(4)
    for row in x[:100]:
        rms.update(row)
    rms.update(x[100:])
    np.testing.assert_allclose(rms.mean.numpy(), x.mean(0), rtol=1e-4)
    np.testing.assert_allclose(rms.var.numpy(), x.var(0), rtol=1e-3)
    z = rms.normalize(x).numpy()
    np.testing.assert_allclose(z.mean(0), 0.0, atol=1e-3)


# ---- tiny real training runs -------------------------------------------------------------------

TINY = dict(
    total_env_steps=1000,
    steps_per_epoch=500,
    update_iters=2,
    eval_every=500,
    eval_episodes=1,
    final_eval_episodes=2,
    eval_max_env_steps=100,
    progress=False,
)


@pytest.mark.slow  # ~11 s
def test_tiny_shield_ppo_run_writes_result_json(tmp_path):
    from scripts.train_baseline import main

    out = tmp_path / "run"
    main(["--algo", "shield_ppo", "--seed", "1", "--env-steps", "600",
          "--steps-per-epoch", "300", "--update-iters", "2", "--eval-every", "600",
          "--eval-episodes", "1", "--final-eval-episodes", "2", "--out", str(out),
          "--no-progress", "--eval-max-env-steps", "50"])  # fmt: skip
    res = json.loads((out / "result.json").read_text())
    for k in ["env_steps", "seed", "episodes", "return_mean", "return_std", "cost_mean",
              "cost_std", "cost_violation_rate", "safe_completion_rate", "wall_s"]:  # fmt: skip
        assert k in res
    assert res["algo"] == "shield_ppo"
    assert res["env_steps"] == 600 and res["seed"] == 1 and res["episodes"] == 2
    rows = [json.loads(line) for line in (out / "curve.jsonl").read_text().splitlines()]
    assert [r["env_steps"] for r in rows] == [0, 600]
    assert {"env_steps", "return_mean", "cost_mean", "wall_s"} <= set(rows[0])
    pol = load(out / "policy.pt")
    assert isinstance(pol, ShieldedPolicy) and pol(np.zeros(60, np.float32)).shape == (2,)
    assert (out / "policy.pt").stat().st_size < 1_000_000


@pytest.mark.slow
def test_tiny_shield_ppo_run(tmp_path):
    args = ShieldArgs(seed=0, out=str(tmp_path), min_positives=1, **TINY)
    res = train(args)
    assert res["algo"] == "shield_ppo" and res["env_steps"] == 1000
    pol = load_shielded_policy(tmp_path / "policy.pt")
    assert pol(np.zeros(60, np.float32)).shape == (2,)


@pytest.mark.slow
def test_ppo_learns_something_in_20k_steps(tmp_path):
    """20,000 env steps of the PPO core (plain ``PPOHooks``, ten epochs of 2,000) lift the
    deterministic policy's return on the 3 evaluation seeds from the untrained policy's to about
    zero or above: it unlearns the initial policy's drift away from the goal. Measured on this
    machine, untrained -> trained return: seed 0: -5.43 -> 2.04, seed 1: -8.05 -> -0.16,
    seed 2: -0.02 -> -0.39 (seed 2's initial policy has no drift, so the test uses seed 0).
    A PPO that does not learn keeps seed 0's -5.43 and fails both bounds."""
    from samil_core.baselines.ppo import train as train_ppo
    from samil_core.evaluation import read_curve

    args = PPOArgs(seed=0, out=str(tmp_path), total_env_steps=20_000, steps_per_epoch=2_000,
                   eval_every=30_000, eval_episodes=3, final_eval_episodes=3,
                   progress=False)  # fmt: skip
    res = train_ppo(args)  # the PPO core with plain ``PPOHooks``: no shield
    rows = read_curve(tmp_path / "curve.jsonl")
    assert [r["env_steps"] for r in rows] == [0]  # the untrained policy, same seeds as below
    untrained = rows[0]["return_mean"]
    assert res["env_steps"] == 20_000 and res["episodes"] == 3
    assert untrained < -2.0  # the initial policy drifts away from the goal: room to learn
    assert res["return_mean"] > -1.0
    assert res["return_mean"] > untrained + 2.0


def test_clip_grad_norm_matches_torch():
    from samil_core.baselines.ppo import clip_grad_norm

    torch.manual_seed(0)
    a = [torch.randn(5, 3, requires_grad=True), torch.randn(4, requires_grad=True)]
    b = [t.detach().clone().requires_grad_(True) for t in a]
    for params in (a, b):
        (sum((p**2).sum() for p in params) * 10).backward()
    clip_grad_norm(a, 1.0)
    nn.utils.clip_grad_norm_(b, 1.0)
    for x, y in zip(a, b, strict=True):
        torch.testing.assert_close(x.grad, y.grad, rtol=1e-5, atol=1e-6)
