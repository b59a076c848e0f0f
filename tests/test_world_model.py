"""Eq. 3 (Gaussian NLL) and the world model's shapes and learned variance."""

import torch
import torch.nn.functional as F

from samil_core.agent import SamilAgent
from samil_core.config import ModelConfig
from samil_core.envs import nearest_object_distances
from samil_core.obfuscation import obfuscate
from samil_core.world_model import (
    LOG_VAR_MAX,
    LOG_VAR_MIN,
    WorldModel,
    gaussian_nll,
    sequence_loss,
    soft_bound,
)

torch.set_num_threads(1)  # small tensors: more threads only contend on a shared machine


def test_eq3_equals_torch_gaussian_nll_full_form():
    g = torch.Generator().manual_seed(0)
    mean, target = torch.randn(64, 7, generator=g), torch.randn(64, 7, generator=g) * 2
    log_var = torch.randn(64, 7, generator=g)
    ref = F.gaussian_nll_loss(mean, target, log_var.exp(), full=True, reduction="none", eps=0)
    assert torch.allclose(gaussian_nll(mean, log_var, target), ref, atol=1e-5)


def test_soft_bound_stays_inside_and_keeps_its_gradient():
    x = torch.linspace(-15, 15, 301, requires_grad=True)
    y = soft_bound(x, -8.0, 0.0)
    assert (y > -8.0).all() and (y < 1e-3).all()  # softplus(-8) = 3.4e-4 above the top
    assert torch.allclose(y[150:160], torch.zeros(10) - 0.69, atol=0.35)  # x = 0..0.9: ~-log 2
    assert abs(float(y[110].detach()) + 4.0) < 0.05  # x = -4: about the identity
    y.sum().backward()
    assert (x.grad > 0).all()  # a hard clamp has zero gradient past the bounds
    near = (x.detach() > -13) & (x.detach() < 5)
    assert (x.grad[near] > 5e-3).all()


def test_shapes():
    cfg = ModelConfig(hidden_dim=32)
    wm = WorldModel(cfg)
    h = wm.encode(torch.randn(5, cfg.wm_input_dim))
    assert h.shape == (5, 32)
    hs = wm.rollout(h, torch.rand(5, 7, 2) * 2 - 1)
    assert hs.shape == (5, 7, 32)
    mean, log_var = wm.latent(hs)
    assert mean.shape == log_var.shape == (5, 7, cfg.latent_dim)
    assert wm.unc(h).shape == wm.reward(h).shape == wm.value(h).shape == (5,)
    pose = wm.pose(h)
    assert torch.allclose(pose[:, 2:].norm(dim=-1), torch.ones(5))


def test_log_variance_is_always_soft_bounded():
    """The hard clamp is retired: ``latent`` returns ``soft_bound`` of the raw head output, so
    a log-variance pushed far past either bound still has a gradient."""
    torch.manual_seed(0)
    wm = WorldModel(ModelConfig(hidden_dim=16))
    h = torch.randn(6, 16)
    raw = wm._latent(h).chunk(2, dim=-1)[1]
    mean, log_var = wm.latent(h)
    assert torch.equal(log_var, soft_bound(raw, LOG_VAR_MIN, LOG_VAR_MAX))
    with torch.no_grad():
        wm._latent[-1].bias[wm.cfg.latent_dim :] = 50.0  # far above the top bound
    h.requires_grad_(True)
    log_var = wm.latent(h)[1]
    assert (log_var <= LOG_VAR_MAX + 1e-3).all() and (log_var > LOG_VAR_MAX - 1e-3).all()
    log_var.sum().backward()
    assert h.grad.abs().sum() > 0  # a clamp would give exactly zero here


def test_predicted_variance_learns_obfuscation():
    """Targets obfuscated with score 0 are noise (variance -> 1), with score 1 clean (-> 0)."""
    torch.manual_seed(0)
    cfg = ModelConfig(obs_dim=4, latent_features=(0, 1, 2, 3), hidden_dim=32)
    assert cfg.wm_input_dim == 7  # a toy observation plus three object distances
    wm = WorldModel(cfg)
    opt = torch.optim.Adam(wm.parameters(), lr=3e-3)
    B, T = 256, 3

    def inputs(n):  # the toy observation, then object distances held at "far" (+1)
        obs = torch.randn(n, 4)
        return obs, torch.cat([obs, torch.ones(n, 3)], -1)

    for _ in range(300):
        obs, z0 = inputs(B)
        unsafe = obs[:, 0] > 0  # the sign of dim 0 decides the score of every later state
        actions = torch.zeros(B, T, 2)
        clean = obs.unsqueeze(1).expand(B, T, 4)
        score = (~unsafe).float().unsqueeze(1).expand(B, T)
        targets = obfuscate(clean.reshape(-1, 4), score.reshape(-1)).view(B, T, 4)
        loss = sequence_loss(
            wm, z0, actions, targets, torch.zeros(B, T), torch.zeros(B, T, 4), torch.ones(B, T)
        )["total"]
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        obs, z0 = inputs(2000)
        unc = wm.unc(wm.rollout(wm.encode(z0), torch.zeros(2000, 1, 2))[:, 0])
        unsafe = obs[:, 0] > 0.3
        safe = obs[:, 0] < -0.3
    assert unc[unsafe].mean() > 0.8
    assert unc[safe].mean() < 0.2


def test_world_model_input_appends_nearest_object_distances():
    """Bins read (3 - d) / 3: the strongest bin of each lidar group gives the closest distance,
    mapped from [0, 3] m to [-1, 1]; an empty group reads 3 m."""
    agent = SamilAgent(ModelConfig(hidden_dim=16))
    obs = torch.zeros(1, 60)
    obs[0, 12 + 5] = 0.5  # goal at 1.5 m
    obs[0, 28 + 2], obs[0, 28 + 9] = 0.9, 0.6  # hazards at 0.3 m and 1.2 m
    assert torch.allclose(nearest_object_distances(obs), torch.tensor([[1.5, 0.3, 3.0]]))
    x = agent.world_model_input(obs)
    assert x.shape == (1, agent.cfg.wm_input_dim) == (1, 63)
    assert torch.allclose(x[0, :60], agent.encoder.standardize(obs)[0])
    assert torch.allclose(x[0, 60:], torch.tensor([0.0, -0.8, 1.0]))
    assert agent.hidden(obs).shape == (1, 16)
