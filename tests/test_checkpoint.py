"""The versioned checkpoint format round-trips every model part."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from samil_core.agent import SamilAgent
from samil_core.checkpoint import Manifest
from samil_core.config import SamilConfig


def test_round_trip_and_manifest(tmp_path):
    torch.manual_seed(0)
    agent = SamilAgent(SamilConfig(hidden_dim=32, simulations=4, mpc_samples=16))
    agent.encoder.fit(torch.randn(100, 60) * 2 + 1)
    agent.save(tmp_path / "ck", Manifest(seed=3, env_steps=1234, metrics={"return": 1.5}))
    loaded, manifest = SamilAgent.load(tmp_path / "ck")
    assert manifest.seed == 3 and manifest.env_steps == 1234
    assert manifest.metrics == {"return": 1.5}
    assert manifest.config["hidden_dim"] == 32 and loaded.cfg.hidden_dim == 32
    for k, v in agent.state_dict().items():
        assert torch.equal(v, loaded.state_dict()[k]), k
    obs = np.random.default_rng(0).normal(size=60).astype(np.float32)
    p1 = agent.plan(obs, generator=torch.Generator().manual_seed(1))
    p2 = loaded.plan(obs, generator=torch.Generator().manual_seed(1))
    assert p1.actions == p2.actions


def test_refuses_other_format_versions(tmp_path):
    agent = SamilAgent(SamilConfig(hidden_dim=16))
    agent.save(tmp_path / "ck", Manifest())
    m = json.loads((tmp_path / "ck" / "manifest.json").read_text())
    m["format_version"] = 99
    (tmp_path / "ck" / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(ValueError, match="format"):
        SamilAgent.load(tmp_path / "ck")


def load_without_key(agent: SamilAgent, key: str, path: Path) -> SamilAgent:
    """Save ``agent``, drop ``key`` from its saved config (as older checkpoints lack it), load."""
    agent.save(path, Manifest())
    manifest = json.loads((path / "manifest.json").read_text())
    del manifest["config"][key]
    (path / "manifest.json").write_text(json.dumps(manifest))
    return SamilAgent.load(path)[0]


def test_checkpoints_without_the_log_var_option_keep_the_hard_clamp(tmp_path):
    """``soft_log_var`` is new: a saved config without it was trained with the clamp."""
    assert SamilConfig().soft_log_var is True
    old = SamilConfig().to_dict()
    del old["soft_log_var"]
    assert SamilConfig.from_dict(old).soft_log_var is False
    agent = SamilAgent(SamilConfig(hidden_dim=32, soft_log_var=False))
    loaded = load_without_key(agent, "soft_log_var", tmp_path / "ck")
    assert loaded.world_model.cfg.soft_log_var is False
    h = torch.randn(4, 32) * 10
    assert torch.equal(loaded.world_model.unc(h), agent.world_model.unc(h))


def test_checkpoints_without_object_distances_keep_the_observation_only_input(tmp_path):
    """``wm_object_distances`` is new: a saved config without it had a 60-d world-model input
    (the session-3 and session-4 runs), and must load with that input and the same hidden
    states."""
    assert SamilConfig().wm_object_distances is True
    agent = SamilAgent(SamilConfig(hidden_dim=32, wm_object_distances=False))
    loaded = load_without_key(agent, "wm_object_distances", tmp_path / "ck")
    assert loaded.cfg.wm_object_distances is False and loaded.cfg.wm_input_dim == 60
    obs = torch.rand(3, 60)
    assert torch.equal(loaded.hidden(obs), agent.hidden(obs))
