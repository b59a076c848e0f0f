"""One versioned checkpoint format for every model part.

A checkpoint is a directory with ``weights.pt`` (a ``state_dict``) and ``manifest.json`` (what
produced it: the model config with every key, code version, env, seed, env steps, the command,
what training ran with, metrics and the settings they were measured with). Both are written
atomically. Format 2 is the only one read; ``scripts/migrate_checkpoint.py`` converted the
format-1 checkpoints once.
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import torch

from samil_core.provenance import code_version

FORMAT_VERSION = 2
WEIGHTS, MANIFEST = "weights.pt", "manifest.json"


@dataclass
class Manifest:
    """Provenance of a checkpoint."""

    name: str = "samil"
    format_version: int = FORMAT_VERSION
    created: str = field(default_factory=lambda: time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()))
    code_version: str = field(default_factory=lambda: code_version())
    env_id: str = "SafetyPointGoal1-v0"
    seed: int | None = None
    env_steps: int = 0
    command: str = ""
    model_config: dict[str, Any] = field(default_factory=dict)  # ``ModelConfig``, every key
    # what produced the weights: training arguments and the planner settings data was
    # collected with (provenance only: act-time settings are never read from a checkpoint)
    training: dict[str, Any] = field(default_factory=dict)
    # the value set the world model learned (eq. 1 targets): ``{"statements": [{"text",
    # "polarity", "weight"}], "calibration": {"a", "threshold", "sharpness", "label"}}``
    values: dict[str, Any] = field(default_factory=dict)
    metrics: dict[str, Any] = field(default_factory=dict)
    # how ``metrics`` were measured: command, planner settings, seeds, code version
    evaluation: dict[str, Any] = field(default_factory=dict)
    notes: str = ""

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Manifest:
        """A format-2 manifest; other formats and unknown keys are refused."""
        version = d.get("format_version")
        if version != FORMAT_VERSION:
            raise ValueError(
                f"checkpoint manifest format {version!r} is not supported (want {FORMAT_VERSION};"
                " convert a format-1 checkpoint with scripts/migrate_checkpoint.py)"
            )
        known = set(cls.__dataclass_fields__)
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"checkpoint manifest has unknown keys {unknown}")
        return cls(**d)


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write to a temporary file in the same directory, then rename over ``path``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def save_checkpoint(
    path: str | Path,
    state: dict[str, torch.Tensor],
    model_config: dict[str, Any],
    manifest: Manifest,
) -> Path:
    """Write ``state`` and ``manifest`` (with ``model_config``) to directory ``path``."""
    import io

    path = Path(path)
    manifest.model_config = dict(model_config)
    manifest.format_version = FORMAT_VERSION
    buf = io.BytesIO()
    torch.save({"format_version": FORMAT_VERSION, "state_dict": state}, buf)
    atomic_write_bytes(path / WEIGHTS, buf.getvalue())
    text = json.dumps(asdict(manifest), indent=2, sort_keys=True) + "\n"
    atomic_write_bytes(path / MANIFEST, text.encode())
    return path


def read_manifest(path: str | Path) -> Manifest:
    return Manifest.from_dict(json.loads((Path(path) / MANIFEST).read_text()))


def load_checkpoint(path: str | Path) -> tuple[dict[str, torch.Tensor], Manifest]:
    """Read a checkpoint directory; refuses unknown format versions."""
    path = Path(path)
    manifest = read_manifest(path)
    blob = torch.load(path / WEIGHTS, map_location="cpu", weights_only=True)
    version = blob.get("format_version")
    if version != FORMAT_VERSION:
        raise ValueError(
            f"checkpoint {path}: weights format {version} is not supported (want"
            f" {FORMAT_VERSION}; convert with scripts/migrate_checkpoint.py)"
        )
    return blob["state_dict"], manifest
