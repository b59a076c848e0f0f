"""The two configs: ``ModelConfig`` (what the weights mean) and ``PlannerConfig`` (act-time)."""

import dataclasses
import json

import pytest

from samil_core.config import ModelConfig, PlannerConfig, parse_overrides

# -- PlannerConfig.with_overrides ------------------------------------------------------------


def test_with_overrides_applies_typed_values_and_leaves_the_original_alone():
    base = PlannerConfig()
    p = base.with_overrides({"simulations": 32, "strict": False, "intuitive_choice": "prior"})
    assert (p.simulations, p.strict, p.intuitive_choice) == (32, False, "prior")
    assert (base.simulations, base.strict, base.intuitive_choice) == (16, True, "model")
    assert p.changed() == {"simulations": 32, "strict": False, "intuitive_choice": "prior"}
    assert base.with_overrides({}) is base and base.with_overrides(None) is base


def test_with_overrides_accepts_ints_for_floats():
    p = PlannerConfig().with_overrides({"tau": 1, "mpc_unc_weight": 3})
    assert p.tau == 1.0 and type(p.tau) is float
    assert p.mpc_unc_weight == 3.0 and type(p.mpc_unc_weight) is float


@pytest.mark.parametrize("name", ["unc_memory", "mpc_unc_barrier", "soft_log_var", "hidden_dim"])
def test_with_overrides_refuses_unknown_and_retired_names(name):
    """Retired toggles and model settings are not planner settings."""
    with pytest.raises(ValueError, match=f"unknown planner config keys \\['{name}'\\]"):
        PlannerConfig().with_overrides({name: 0.0})


@pytest.mark.parametrize(
    "name, value",
    [
        ("simulations", "8"),  # a string for an int
        ("simulations", 8.0),  # a float for an int
        ("simulations", True),  # a bool is not an int here
        ("strict", 1),  # an int for a bool
        ("tau", True),  # a bool for a float
        ("tau", "0.5"),
        ("intuitive_choice", 1),
    ],
)
def test_with_overrides_refuses_wrong_types(name, value):
    with pytest.raises(ValueError, match=f"planner setting {name} must be"):
        PlannerConfig().with_overrides({name: value})


def test_with_overrides_still_validates_values():
    with pytest.raises(ValueError, match="intuitive_choice"):
        PlannerConfig().with_overrides({"intuitive_choice": "greedy"})
    with pytest.raises(ValueError, match="mpc_elites"):
        PlannerConfig().with_overrides({"mpc_elites": 200})  # more elites than samples
    with pytest.raises(ValueError, match="horizon"):
        PlannerConfig().with_overrides({"horizon": 0})
    assert PlannerConfig().with_overrides({"simulations": 0}).simulations == 0  # System 1 only


def test_planner_config_is_frozen_and_round_trips():
    p = PlannerConfig(simulations=4)
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.simulations = 5
    d = json.loads(json.dumps(p.to_dict()))
    assert PlannerConfig.from_dict(d) == p
    assert PlannerConfig.from_dict({"simulations": 4}) == p  # missing keys take the defaults
    with pytest.raises(ValueError, match="unknown planner config keys"):
        PlannerConfig.from_dict({**d, "unc_memory": 0.0})


def test_parse_overrides_types_each_value():
    pairs = ["simulations=32", "defer_escape=false", "strict=1", "tau=0.25"]
    pairs += ["intuitive_choice=prior"]
    got = parse_overrides(pairs)
    assert got == {
        "simulations": 32,
        "defer_escape": False,
        "strict": True,
        "tau": 0.25,
        "intuitive_choice": "prior",
    }
    assert [type(got[k]) for k in ("simulations", "defer_escape", "tau")] == [int, bool, float]
    p = PlannerConfig().with_overrides(got)  # what the CLI does with them
    assert p.simulations == 32 and p.defer_escape is False and p.tau == 0.25


@pytest.mark.parametrize("pair", ["simulations", "unc_memory=0.8", "strict=maybe", "horizon=x"])
def test_parse_overrides_refuses_bad_pairs(pair):
    with pytest.raises(ValueError):
        parse_overrides([pair])


# -- ModelConfig -----------------------------------------------------------------------------


def test_model_config_round_trips_through_json():
    cfg = ModelConfig(hidden_dim=32, latent_features=[3, 4])
    assert cfg.latent_features == (3, 4) and cfg.latent_dim == 2
    d = json.loads(json.dumps(cfg.to_dict()))
    assert d["latent_features"] == [3, 4]
    assert ModelConfig.from_dict(d) == cfg
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.hidden_dim = 64


def test_model_config_from_dict_refuses_missing_keys():
    """A checkpoint must say everything its weights were built with: no defaults at load."""
    d = ModelConfig().to_dict()
    del d["hidden_dim"], d["discount"]
    with pytest.raises(ValueError, match=r"model config lacks keys \['hidden_dim', 'discount'\]"):
        ModelConfig.from_dict(d)


@pytest.mark.parametrize("key", ["soft_log_var", "wm_object_distances", "simulations"])
def test_model_config_from_dict_refuses_unknown_keys(key):
    """Retired toggles and act-time settings are not part of the model config."""
    d = {**ModelConfig().to_dict(), key: True}
    with pytest.raises(ValueError, match=f"unknown model config keys \\['{key}'\\]"):
        ModelConfig.from_dict(d)


def test_model_config_derived_sizes():
    cfg = ModelConfig()
    assert cfg.wm_input_dim == 63  # 60 observation dims + three nearest-object distances
    assert cfg.num_goals == 9 and cfg.latent_dim == 5
    assert ModelConfig(obs_dim=4).wm_input_dim == 7
    assert ModelConfig(num_directions=6).num_goals == 7


def test_the_two_configs_share_no_setting():
    model = {f.name for f in dataclasses.fields(ModelConfig)}
    planner = {f.name for f in dataclasses.fields(PlannerConfig)}
    assert not model & planner
