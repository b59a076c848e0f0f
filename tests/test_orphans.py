"""``app.orphans``: a child started through it dies with its parent, however the parent dies,
and no Python runs between fork and exec (``preexec_fn`` is not used)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

from tests.conftest import REPO

PARENT = """
import signal, subprocess, sys, time
from app.orphans import guarded
child = subprocess.Popen(guarded(["-c", "import time; time.sleep(120)"], signal.SIGTERM))
print(child.pid, flush=True)
time.sleep(120)
"""


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie (exited, not reaped by its new parent yet) is gone for our purposes
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def test_a_guarded_child_dies_when_its_parent_is_killed():
    parent = subprocess.Popen([sys.executable, "-c", PARENT], cwd=REPO, stdout=subprocess.PIPE)
    child = int(parent.stdout.readline())
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:  # the child has exec'd into its command
        with open(f"/proc/{child}/cmdline", "rb") as f:
            cmdline = f.read()
        if b"time.sleep(120)" in cmdline and b"app.orphans" not in cmdline:
            break
        time.sleep(0.05)
    assert alive(child)
    parent.send_signal(signal.SIGKILL)
    parent.wait(timeout=10)
    deadline = time.monotonic() + 10
    while alive(child) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not alive(child)


def test_a_child_whose_parent_is_already_gone_does_not_run(tmp_path):
    marker = tmp_path / "ran"
    r = subprocess.run(
        [sys.executable, "-m", "app.orphans", "15", "1", "-c", f"open({str(marker)!r}, 'w')"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert r.returncode != 0 and "exited before" in r.stderr and not marker.exists()
