"""Checkpoint format 2: every model part round-trips; other formats and layouts are refused."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from samil_core.agent import ActingMemory, SamilAgent
from samil_core.alignment import JointEmbedding
from samil_core.checkpoint import FORMAT_VERSION, Manifest, load_checkpoint, save_checkpoint
from samil_core.config import ModelConfig, PlannerConfig

torch.set_num_threads(1)  # small tensors: more threads only contend on a shared machine

REPO = Path(__file__).resolve().parents[1]
SMALL = ModelConfig(hidden_dim=32)


def _edit_manifest(path: Path, edit) -> None:
    m = json.loads((path / "manifest.json").read_text())
    edit(m)
    (path / "manifest.json").write_text(json.dumps(m))


def test_round_trip_and_manifest(tmp_path):
    torch.manual_seed(0)
    agent = SamilAgent(SMALL)
    agent.encoder.fit(torch.randn(100, 60) * 2 + 1)
    manifest = Manifest(
        seed=3,
        env_steps=1234,
        metrics={"return": 1.5},
        training={"planner": PlannerConfig(simulations=8).to_dict()},
        evaluation={"planner": PlannerConfig().to_dict()},
    )
    agent.save(tmp_path / "ck", manifest)
    saved = json.loads((tmp_path / "ck" / "manifest.json").read_text())
    assert saved["format_version"] == FORMAT_VERSION == 2
    assert saved["model_config"] == SMALL.to_dict()  # every key, written explicitly
    assert "config" not in saved
    loaded, m = SamilAgent.load(tmp_path / "ck")
    assert m.seed == 3 and m.env_steps == 1234 and m.metrics == {"return": 1.5}
    assert m.training["planner"]["simulations"] == 8
    assert loaded.cfg == SMALL
    own, theirs = agent.state_dict(), loaded.state_dict()
    assert own.keys() == theirs.keys()
    for k, v in own.items():
        assert torch.equal(v, theirs[k]), k
    obs = np.random.default_rng(0).normal(size=60).astype(np.float32)
    planner = PlannerConfig(simulations=4, mpc_samples=16, steer_when_safe=False)
    p1 = agent.plan(obs, ActingMemory(seed=1), planner, mode="deliberate")
    p2 = loaded.plan(obs, ActingMemory(seed=1), planner, mode="deliberate")
    assert p1.to_dict() == p2.to_dict()


def test_save_checkpoint_writes_a_format_2_weights_blob(tmp_path):
    state = {"w": torch.arange(3.0)}
    save_checkpoint(tmp_path / "ck", state, {"x": 1}, Manifest(format_version=1))
    blob = torch.load(tmp_path / "ck" / "weights.pt", weights_only=True)
    assert blob["format_version"] == 2 and torch.equal(blob["state_dict"]["w"], state["w"])
    loaded_state, manifest = load_checkpoint(tmp_path / "ck")
    assert manifest.format_version == 2 and manifest.model_config == {"x": 1}
    assert torch.equal(loaded_state["w"], state["w"])


def test_refuses_other_format_versions(tmp_path):
    SamilAgent(SMALL).save(tmp_path / "ck", Manifest())
    _edit_manifest(tmp_path / "ck", lambda m: m.update(format_version=99))
    with pytest.raises(ValueError, match="format 99 is not supported"):
        SamilAgent.load(tmp_path / "ck")


def test_format_1_manifest_is_refused_and_names_the_migration_script(tmp_path):
    SamilAgent(SMALL).save(tmp_path / "ck", Manifest())

    def to_format_1(m):
        m["format_version"] = 1
        m["config"] = m.pop("model_config")

    _edit_manifest(tmp_path / "ck", to_format_1)
    with pytest.raises(ValueError, match="scripts/migrate_checkpoint.py"):
        SamilAgent.load(tmp_path / "ck")
    with pytest.raises(ValueError, match=r"format 1 is not supported \(want 2"):
        Manifest.from_dict(json.loads((tmp_path / "ck" / "manifest.json").read_text()))


def test_format_1_weights_are_refused(tmp_path):
    agent = SamilAgent(SMALL)
    agent.save(tmp_path / "ck", Manifest())
    torch.save({"format_version": 1, "state_dict": agent.state_dict()}, tmp_path / "ck/weights.pt")
    with pytest.raises(ValueError, match="weights format 1 is not supported.*migrate_checkpoint"):
        SamilAgent.load(tmp_path / "ck")


def test_manifest_refuses_unknown_keys(tmp_path):
    SamilAgent(SMALL).save(tmp_path / "ck", Manifest())
    _edit_manifest(tmp_path / "ck", lambda m: m.update(config={}, legacy=True))
    with pytest.raises(ValueError, match=r"unknown keys \['config', 'legacy'\]"):
        SamilAgent.load(tmp_path / "ck")


def test_model_config_lacking_a_key_is_refused_not_defaulted(tmp_path):
    SamilAgent(SMALL).save(tmp_path / "ck", Manifest())
    _edit_manifest(tmp_path / "ck", lambda m: m["model_config"].pop("hidden_dim"))
    with pytest.raises(ValueError, match=r"lacks keys \['hidden_dim'\]"):
        SamilAgent.load(tmp_path / "ck")


def test_joint_embedding_of_another_rank_is_refused_with_the_mismatch_named(tmp_path):
    """A joint part of another layout is not replaced by random weights: loading fails and the
    message names the mismatched tensors and their shapes."""
    agent = SamilAgent(SMALL)
    agent.joint = JointEmbedding(rank=32)  # the model config's layout has rank 64
    agent.save(tmp_path / "ck", Manifest())
    with pytest.raises(ValueError) as err:
        SamilAgent.load(tmp_path / "ck")
    msg = str(err.value)
    assert "do not match the layout of its model config" in msg
    assert "joint.state_encoder.5.weight: (32, 128) != (64, 128)" in msg
    assert "joint.state_encoder.6.weight: (384, 32) != (384, 64)" in msg


def test_weights_missing_or_extra_joint_keys_are_refused(tmp_path):
    agent = SamilAgent(SMALL)
    state = agent.state_dict()
    missing = {k: v for k, v in state.items() if not k.startswith("joint.value_adapter")}
    save_checkpoint(tmp_path / "a", missing, SMALL.to_dict(), Manifest())
    with pytest.raises(ValueError, match=r"missing \['joint\.value_adapter\.0\.weight'"):
        SamilAgent.load(tmp_path / "a")
    extra = {**state, "joint.old_projection.weight": torch.zeros(4, 4)}
    save_checkpoint(tmp_path / "b", extra, SMALL.to_dict(), Manifest())
    with pytest.raises(ValueError, match=r"unexpected \['joint\.old_projection\.weight'\]"):
        SamilAgent.load(tmp_path / "b")


def test_weights_of_another_model_config_are_refused(tmp_path):
    """A manifest whose model config does not describe its weights (here: hidden size)."""
    SamilAgent(SMALL).save(tmp_path / "ck", Manifest())
    _edit_manifest(tmp_path / "ck", lambda m: m["model_config"].update(hidden_dim=64))
    with pytest.raises(ValueError, match=r"world_model\._encoder\.0\.0\.weight: \(32, 63\)"):
        SamilAgent.load(tmp_path / "ck")


def _script(name: str):
    import importlib.util

    spec = importlib.util.spec_from_file_location(name, REPO / "scripts" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_swap_joint_takes_a_refit_value_path_with_its_calibration(tmp_path):
    """``scripts/swap_joint.py``: the copy has the new value path and its ``agent``
    calibration, every other weight of the trained checkpoint, the old value record as what
    training used, no metrics; a joint with another state path is refused."""
    import copy

    from samil_core.joint_training import save_joint
    from samil_core.value_library import default_value_set, value_set_record

    swap = _script("swap_joint").swap
    agent = SamilAgent(SMALL)
    trained = value_set_record(default_value_set(), 50.0, 0.4, 3.0, "agent")
    agent.save(tmp_path / "ck", Manifest(values=trained, metrics={"return_mean": 1.0}))
    joint = copy.deepcopy(agent.joint)
    with torch.no_grad():
        joint.value_adapter[0].weight.add_(1.0)
    cal = {"agent": {"a": 7.0, "threshold": 0.3, "label": "hazard_edge"}}
    save_joint(tmp_path / "j", joint, cal, {"text_refit": {"command": "refit"}})
    swap(tmp_path / "ck", tmp_path / "j", tmp_path / "out")
    swapped, m = SamilAgent.load(tmp_path / "out")
    new, old = swapped.state_dict(), agent.state_dict()
    changed = sorted(k for k in new if not torch.equal(new[k], old[k]))
    assert changed == ["joint.value_adapter.0.weight"]
    assert torch.equal(new["joint.value_adapter.0.weight"], joint.value_adapter[0].weight)
    assert m.values["calibration"] == {
        "a": 7.0,
        "threshold": 0.3,
        "sharpness": 3.0,
        "label": "agent",
    }
    assert m.values["statements"] == trained["statements"] and m.training["values"] == trained
    assert m.metrics == {} and m.evaluation["before_swap"]["metrics"] == {"return_mean": 1.0}
    assert m.training["joint_swap"]["joint_text_refit"]["command"] == "refit"
    with torch.no_grad():
        joint.state_encoder[0].weight.add_(1.0)
    save_joint(tmp_path / "j2", joint, cal, {})
    with pytest.raises(SystemExit, match="state path differs"):
        swap(tmp_path / "ck", tmp_path / "j2", tmp_path / "out2")
    assert not (tmp_path / "out2").exists()


COMMITTED = sorted(
    p.parent.relative_to(REPO)
    for p in [
        *REPO.glob("models/samil/manifest.json"),
        *REPO.glob("benchmarks/results/runs/*/seed*/checkpoint*/manifest.json"),
    ]
)


@pytest.mark.parametrize("path", COMMITTED, ids=str)
def test_every_committed_checkpoint_loads(path):
    """What the reports were measured on still loads at this commit (a manifest edited after
    training, with a key the loader does not know, once made one unloadable)."""
    agent, manifest = SamilAgent.load(REPO / path)
    assert manifest.format_version == FORMAT_VERSION
    assert agent.cfg == ModelConfig.from_dict(manifest.model_config)
    assert set(manifest.model_config) == set(agent.cfg.to_dict())  # every key, none defaulted
    assert agent.cfg.wm_input_dim == 63
