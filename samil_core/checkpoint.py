"""One versioned checkpoint format for every model part.

A checkpoint is a directory with ``weights.pt`` (a ``state_dict``) and ``manifest.json`` (what
produced it: config, code version, env, seed, env steps, metrics). Both are written atomically.
"""

from __future__ import annotations

import json
import os
import subprocess
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import torch

FORMAT_VERSION = 1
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
    metrics: dict[str, Any] = field(default_factory=dict)
    config: dict[str, Any] = field(default_factory=dict)
    notes: str = ""

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Manifest:
        known = set(cls.__dataclass_fields__)
        return cls(**{k: v for k, v in d.items() if k in known})


def code_version() -> str:
    """The git commit of this checkout, or ``unknown``."""
    try:
        out = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            cwd=Path(__file__).parent,
            capture_output=True,
            text=True,
            timeout=5,
        )
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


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
    path: str | Path, state: dict[str, torch.Tensor], config: dict[str, Any], manifest: Manifest
) -> Path:
    """Write ``state`` and ``manifest`` (with ``config``) to directory ``path``."""
    import io

    path = Path(path)
    manifest.config = dict(config)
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
    if version != FORMAT_VERSION or manifest.format_version != FORMAT_VERSION:
        raise ValueError(f"checkpoint format {version} is not supported (want {FORMAT_VERSION})")
    return blob["state_dict"], manifest
