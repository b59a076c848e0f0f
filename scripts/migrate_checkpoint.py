"""Convert a format-1 SAMIL checkpoint to format 2, in place, with what it was trained with.

Usage: python scripts/migrate_checkpoint.py models/samil [--trained-with-planner KEY=VALUE ...]

Format 1 kept one mixed config whose missing keys took "legacy defaults" at load. Format 2 has
the model config with every key, refuses a checkpoint that lacks one, and records the planner
settings of training as provenance only. The session-5 checkpoints (``models/samil``) collected
their data with System 1 = the prior and without the deferral escape (the rules of their
commit c656405), at the collection settings simulations=8, mpc_samples=48, mpc_iterations=2;
those are the defaults of ``--trained-with-planner`` here.
"""

from __future__ import annotations

import argparse
import io
import json
from pathlib import Path
from typing import Any

import torch

from samil_core.checkpoint import FORMAT_VERSION, MANIFEST, WEIGHTS, atomic_write_bytes
from samil_core.config import LATER_KEYS, ModelConfig, PlannerConfig, parse_overrides
from samil_core.targets import DEFAULT_SHARPNESS
from samil_core.value_library import default_value_set, value_set_record

SESSION5_TRAINING_PLANNER = [
    "intuitive_choice=prior",
    "defer_escape=false",
    "simulations=8",
    "mpc_samples=48",
    "mpc_iterations=2",
]
# settings of format 1 that no longer exist; a checkpoint is converted only if they were off
RETIRED_OFF = {"unc_memory": 0.0, "mpc_unc_barrier": 0.0}
# format-1 settings that format 2 fixes; a checkpoint is converted only at these values
FIXED = {"soft_log_var": True, "wm_object_distances": True}
# the "agent" calibration of the joint weights format-1 checkpoints embed (models/joint before
# its value path was refit, session 24): what their training targets used
FORMAT1_AGENT_CALIBRATION = {"a": 56.47670859668695, "threshold": 0.4039707040297391}


def migrate(path: Path, trained_with: list[str]) -> dict[str, Any]:
    """Rewrite ``path``'s manifest and weights as format 2; returns the new manifest."""
    old = json.loads((path / MANIFEST).read_text())
    if old.get("format_version") != 1:
        raise SystemExit(f"{path}: format {old.get('format_version')}, not 1: nothing to do")
    cfg = dict(old["config"])
    for key, want in {**FIXED, **RETIRED_OFF}.items():
        if cfg.get(key) != want:
            raise SystemExit(f"{path}: {key}={cfg.get(key)!r}; this code only serves {want!r}")
    model_keys = ModelConfig.__dataclass_fields__
    missing = [k for k in model_keys if k not in cfg and k not in LATER_KEYS]
    if missing:
        raise SystemExit(f"{path}: its config lacks the model keys {missing}")
    model = ModelConfig.from_dict({k: cfg[k] for k in model_keys if k in cfg})
    planner_keys = PlannerConfig.__dataclass_fields__
    act = {k: v for k, v in cfg.items() if k in planner_keys}
    planner = PlannerConfig.from_dict(act).with_overrides(parse_overrides(trained_with))
    cal = FORMAT1_AGENT_CALIBRATION
    new = {
        "format_version": FORMAT_VERSION,
        "name": old["name"],
        "created": old["created"],
        "code_version": old["code_version"],
        "env_id": old["env_id"],
        "seed": old["seed"],
        "env_steps": old["env_steps"],
        "command": old["command"],
        "model_config": model.to_dict(),
        "training": {
            "planner": planner.to_dict(),
            "retired_settings": {k: cfg[k] for k in (*FIXED, *RETIRED_OFF)},
            "migrated_from_format": 1,
        },
        # the session-5 training targets: the default value set, the joint weights' "agent"
        # calibration, sharpness 3 (training.joint_score_fn at c656405)
        "values": value_set_record(
            default_value_set(), cal["a"], cal["threshold"], DEFAULT_SHARPNESS, "agent"
        ),
        "metrics": {},
        "evaluation": {
            "note": "format-1 metrics, measured with the global torch RNG (not reproducible by"
            " the current harness); re-measure with scripts/evaluate_samil.py --update-manifest",
            "previous_metrics": old.get("metrics", {}),
        },
        "notes": old.get("notes", ""),
    }
    blob = torch.load(path / WEIGHTS, map_location="cpu", weights_only=True)
    if blob.get("format_version") != 1:
        raise SystemExit(f"{path}: weights format {blob.get('format_version')}, not 1")
    buf = io.BytesIO()
    torch.save({"format_version": FORMAT_VERSION, "state_dict": blob["state_dict"]}, buf)
    atomic_write_bytes(path / WEIGHTS, buf.getvalue())
    text = json.dumps(new, indent=2, sort_keys=True) + "\n"
    atomic_write_bytes(path / MANIFEST, text.encode())
    return new


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("checkpoint", type=Path)
    p.add_argument(
        "--trained-with-planner",
        nargs="*",
        default=SESSION5_TRAINING_PLANNER,
        metavar="KEY=VALUE",
    )
    a = p.parse_args()
    new = migrate(a.checkpoint, a.trained_with_planner)
    print(json.dumps({k: new[k] for k in ("model_config", "training")}, indent=2))


if __name__ == "__main__":
    main()
