"""Give a trained SAMIL checkpoint a refit joint embedding's value path, without retraining.

Usage: python scripts/swap_joint.py CHECKPOINT --out DIR [--joint models/joint]

``joint_training.refit_value_path`` (the joint embedding's second stage) trains the value path
alone; the state path stays bit for bit the stage-1 one that a checkpoint trained on those
weights embeds. This writes a copy of CHECKPOINT to DIR whose embedded joint embedding is
``--joint``'s, refused unless every state-path tensor is identical. The value record keeps its
statements and takes ``--joint``'s ``agent`` calibration (the same set, recalibrated for the new
value path), so that plan-time values, the service's scores and ``distill`` targets read the
set as the new value path does. What the world model was trained with stays in
``training.values``; the metrics are cleared (the old ones go to ``evaluation.before_swap``):
measure them again with ``scripts/evaluate_samil.py --update-manifest``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import torch

from samil_core.checkpoint import load_checkpoint, save_checkpoint
from samil_core.joint_training import DEFAULT_JOINT_PATH, JOINT_MANIFEST, load_joint
from samil_core.provenance import code_version, command_line
from samil_core.value_library import default_value_set, value_set_record

VALUE_PATH = "joint.value_adapter."


def swap(checkpoint: Path, joint_dir: Path, out: Path) -> dict[str, Any]:
    """Write CHECKPOINT with ``joint_dir``'s joint embedding to ``out``; returns the manifest."""
    state, manifest = load_checkpoint(checkpoint)
    joint, calibration = load_joint(joint_dir)
    new = {f"joint.{k}": v for k, v in joint.state_dict().items()}
    if set(new) != {k for k in state if k.startswith("joint.")}:
        raise SystemExit(f"{checkpoint}: its joint embedding has another layout than {joint_dir}'s")
    differ = [k for k in new if not k.startswith(VALUE_PATH) and not torch.equal(new[k], state[k])]
    if differ:
        raise SystemExit(
            f"{checkpoint}: its joint embedding's state path differs from {joint_dir}'s"
            f" ({', '.join(differ)}): it was trained on other stage-1 weights"
        )
    own = [(s["text"], s["polarity"], s["weight"]) for s in manifest.values["statements"]]
    agent_set = [(v.text, v.polarity.value, v.weight) for v in default_value_set()]
    if own != agent_set:
        raise SystemExit(
            f"{checkpoint}: its value set is not the default training set, and {joint_dir}"
            " holds a calibration for that set only"
        )
    changed = [k for k in new if not torch.equal(new[k], state[k])]
    cal = calibration["agent"]
    old_values = manifest.values
    manifest.values = value_set_record(
        default_value_set(),
        cal["a"],
        cal["threshold"],
        old_values["calibration"]["sharpness"],
        "agent",
    )
    joint_manifest = json.loads((joint_dir / JOINT_MANIFEST).read_text())
    manifest.training = dict(manifest.training) | {
        "values": old_values,  # the world model's eq. 1 targets were built with these
        "joint_swap": {
            "from": str(checkpoint),
            "joint": str(joint_dir),
            "joint_text_refit": {
                k: joint_manifest.get("text_refit", {}).get(k)
                for k in ("command", "code_version", "created")
            },
            "changed_tensors": changed,
            "command": command_line(),
            "code_version": code_version(),
            "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        },
    }
    manifest.evaluation = {"before_swap": {"metrics": manifest.metrics, **manifest.evaluation}}
    manifest.metrics = {}
    state = dict(state) | new
    save_checkpoint(out, state, manifest.model_config, manifest)
    return {"values": manifest.values, "joint_swap": manifest.training["joint_swap"]}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("checkpoint", type=Path)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--joint", type=Path, default=DEFAULT_JOINT_PATH)
    a = p.parse_args()
    if a.out.resolve() == a.checkpoint.resolve():
        raise SystemExit("--out must be another directory (the trained checkpoint is kept)")
    print(json.dumps(swap(a.checkpoint, a.joint, a.out), indent=2))


if __name__ == "__main__":
    main()
