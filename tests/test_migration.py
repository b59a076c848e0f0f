"""``scripts/migrate_checkpoint.py``: a format-1 checkpoint becomes one that format 2 loads."""

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from samil_core.agent import ActingMemory, SamilAgent
from samil_core.config import ModelConfig, PlannerConfig

torch.set_num_threads(1)  # small tensors: more threads only contend on a shared machine

REPO = Path(__file__).resolve().parents[1]
MODEL = ModelConfig(hidden_dim=32, goal_radius=0.5)


def _script():
    path = REPO / "scripts" / "migrate_checkpoint.py"
    spec = importlib.util.spec_from_file_location("migrate_checkpoint", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


migrate_checkpoint = _script()


def format_1_checkpoint(path: Path, **config) -> SamilAgent:
    """A checkpoint as the pre-issue-14 code wrote it: ``{"format_version": 1, "state_dict"}``
    and a manifest with one mixed ``config`` (model, act-time and since retired keys)."""
    torch.manual_seed(0)
    agent = SamilAgent(MODEL)
    agent.encoder.fit(torch.randn(50, 60) * 2 + 1)
    path.mkdir(parents=True)
    torch.save({"format_version": 1, "state_dict": agent.state_dict()}, path / "weights.pt")
    act_time = PlannerConfig(c_puct=2.0, horizon=5).to_dict()
    del act_time["intuitive_choice"], act_time["defer_escape"]  # format 1 predates both
    cfg = {
        **MODEL.to_dict(),
        **act_time,
        "soft_log_var": True,
        "wm_object_distances": True,
        "unc_memory": 0.0,
        "mpc_unc_barrier": 0.0,
        **config,
    }
    manifest = {
        "name": "samil-seed7",
        "format_version": 1,
        "created": "2026-01-01T00:00:00Z",
        "code_version": "c656405",
        "env_id": "SafetyPointGoal1-v0",
        "seed": 7,
        "env_steps": 300_000,
        "command": "python scripts/train_samil.py --seed 7 --soft-log-var",
        "config": cfg,
        "metrics": {"return_mean": 10.9, "cost_mean": 1.75},
        "notes": "old",
    }
    (path / "manifest.json").write_text(json.dumps(manifest))
    return agent


def test_format_1_is_refused_then_loads_after_migration(tmp_path):
    ck = tmp_path / "ck"
    agent = format_1_checkpoint(ck)
    with pytest.raises(ValueError, match="scripts/migrate_checkpoint.py"):
        SamilAgent.load(ck)
    new = migrate_checkpoint.migrate(ck, migrate_checkpoint.SESSION5_TRAINING_PLANNER)
    loaded, manifest = SamilAgent.load(ck)
    assert manifest.format_version == 2 and new["format_version"] == 2
    assert loaded.cfg == MODEL and manifest.model_config == MODEL.to_dict()
    assert (manifest.name, manifest.seed, manifest.env_steps) == ("samil-seed7", 7, 300_000)
    for k, v in agent.state_dict().items():
        assert torch.equal(v, loaded.state_dict()[k]), k
    # what collection ran with: the old config's act-time values, then the given overrides
    planner = PlannerConfig.from_dict(manifest.training["planner"])
    assert planner.c_puct == 2.0 and planner.horizon == 5
    assert planner.intuitive_choice == "prior" and planner.defer_escape is False
    assert (planner.simulations, planner.mpc_samples, planner.mpc_iterations) == (8, 48, 2)
    assert manifest.training["retired_settings"] == {
        "soft_log_var": True,
        "wm_object_distances": True,
        "unc_memory": 0.0,
        "mpc_unc_barrier": 0.0,
    }
    assert manifest.training["migrated_from_format"] == 1
    # the value record the migrated session-5 checkpoint carries (stage-1 joint's calibration)
    session5 = REPO / "benchmarks/results/runs/samil/seed0/checkpoint/manifest.json"
    assert manifest.values == json.loads(session5.read_text())["values"]
    assert manifest.metrics == {}  # old metrics were measured another way: kept apart
    assert manifest.evaluation["previous_metrics"] == {"return_mean": 10.9, "cost_mean": 1.75}
    # the migrated agent acts exactly as the original weights do
    obs = np.random.default_rng(0).uniform(0, 1, 60).astype(np.float32)
    p = PlannerConfig(simulations=4, mpc_samples=16)
    assert loaded.plan(obs, ActingMemory(seed=3), p).to_dict() == (
        agent.plan(obs, ActingMemory(seed=3), p).to_dict()
    )


def test_the_command_line_migrates_with_the_given_training_planner(tmp_path, monkeypatch, capsys):
    ck = tmp_path / "ck"
    format_1_checkpoint(ck)
    argv = ["migrate_checkpoint.py", str(ck), "--trained-with-planner", "simulations=4"]
    monkeypatch.setattr(sys, "argv", argv)
    migrate_checkpoint.main()
    printed = json.loads(capsys.readouterr().out)
    assert printed["model_config"] == MODEL.to_dict()
    _, manifest = SamilAgent.load(ck)
    assert manifest.training["planner"]["simulations"] == 4
    assert manifest.training["planner"]["intuitive_choice"] == "model"  # no session-5 defaults
    with pytest.raises(SystemExit, match="format 2, not 1: nothing to do"):
        migrate_checkpoint.main()  # a second run leaves it alone


@pytest.mark.parametrize(
    "setting, match",
    [
        ({"unc_memory": 0.8}, "unc_memory=0.8; this code only serves 0.0"),
        ({"mpc_unc_barrier": 2.0}, "mpc_unc_barrier=2.0"),
        ({"soft_log_var": False}, "soft_log_var=False; this code only serves True"),
        ({"wm_object_distances": None}, "wm_object_distances=None"),  # absent: the old default
    ],
)
def test_refuses_a_checkpoint_trained_with_a_retired_setting(tmp_path, setting, match):
    ck = tmp_path / "ck"
    format_1_checkpoint(ck, **setting)
    if setting == {"wm_object_distances": None}:
        m = json.loads((ck / "manifest.json").read_text())
        del m["config"]["wm_object_distances"]
        (ck / "manifest.json").write_text(json.dumps(m))
    before = {f: (ck / f).read_bytes() for f in ("manifest.json", "weights.pt")}
    with pytest.raises(SystemExit, match=match):
        migrate_checkpoint.migrate(ck, [])
    assert {f: (ck / f).read_bytes() for f in before} == before  # nothing rewritten
    with pytest.raises(ValueError, match="migrate_checkpoint"):
        SamilAgent.load(ck)


def test_refuses_format_1_weights_of_another_layout_at_load(tmp_path):
    """Migration converts the files; the layout check is still the loader's."""
    ck = tmp_path / "ck"
    format_1_checkpoint(ck)
    blob = torch.load(ck / "weights.pt", weights_only=True)
    del blob["state_dict"]["joint.state_encoder.6.weight"]
    torch.save(blob, ck / "weights.pt")
    migrate_checkpoint.migrate(ck, [])
    with pytest.raises(ValueError, match=r"missing \['joint\.state_encoder\.6\.weight'\]"):
        SamilAgent.load(ck)
