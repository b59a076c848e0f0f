"""Child processes that die with their parent (Linux ``PR_SET_PDEATHSIG``), set without Python
code in the forked child.

``subprocess``'s ``preexec_fn`` runs Python between fork and exec, which can deadlock while
other threads hold locks (the worker's heartbeat thread does). So the child is
``python -m app.orphans SIG PARENT_PID ARGS...``: it sets the death signal itself, first thing,
exits if its parent is already gone (it died before the signal was set), then execs
``python ARGS...``; the death signal survives exec.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys

PR_SET_PDEATHSIG = 1


def guarded(args: list[str], sig: signal.Signals) -> list[str]:
    """The command line ``python ARGS`` that receives ``sig`` when this process dies."""
    return [sys.executable, "-m", "app.orphans", str(int(sig)), str(os.getpid()), *args]


def main(argv: list[str]) -> None:
    sig, parent, args = int(argv[0]), int(argv[1]), argv[2:]
    try:
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, sig)
    except (OSError, AttributeError):  # not Linux: no death signal, run anyway
        pass
    if os.getppid() != parent:
        sys.exit(f"parent {parent} exited before {args[:2]} started")
    os.execv(sys.executable, [sys.executable, *args])


if __name__ == "__main__":
    main(sys.argv[1:])
