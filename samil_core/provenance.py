"""What produced a result file or a checkpoint: code version, command, library versions."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path
from typing import Any


def _git(*args: str) -> str:
    out = subprocess.run(
        ["git", *args], cwd=Path(__file__).parent, capture_output=True, text=True, timeout=5
    )
    return out.stdout.strip()


def _checkout_version() -> str:
    try:
        head = _git("rev-parse", "--short", "HEAD")
        dirty = _git("status", "--porcelain", "--untracked-files=no")
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    if not head:
        return "unknown"
    return head + ("+dirty" if dirty else "")


_AT_IMPORT = _checkout_version()


def code_version() -> str:
    """The git commit of the code this process runs (``+dirty`` with uncommitted changes), or
    ``unknown``: the checkout's as it was when this module was imported, so that a run of hours
    that outlives a commit (a 1e6-step training run) still names the code it runs."""
    return _AT_IMPORT


def command_line(argv: list[str] | None = None) -> str:
    """The command that is running, as a person would type it (``python script.py args``)."""
    args = sys.argv if argv is None else argv
    return " ".join(["python", *args])


def provenance(command: str | None = None, **configs: Any) -> dict[str, Any]:
    """``{"commit", "command", "created", "versions", **configs}`` for a result file."""
    import numpy
    import torch

    return {
        "commit": code_version(),
        "command": command or command_line(),
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "versions": {
            "python": sys.version.split()[0],
            "torch": torch.__version__,
            "numpy": numpy.__version__,
        },
        **configs,
    }
