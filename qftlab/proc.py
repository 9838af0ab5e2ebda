"""Child processes that never outlive their parent.

``qftlab serve`` starts an engine and a rig emulator; tests start whole services. If the parent
dies without cleaning up (SIGKILL, a crashed test run), Linux's ``PR_SET_PDEATHSIG`` makes the
kernel send the child SIGTERM, so no orphan keeps spinning on a port.
"""

from __future__ import annotations

import ctypes
import signal
import sys

__all__ = ["die_with_parent"]

_PR_SET_PDEATHSIG = 1


def die_with_parent() -> None:
    """For ``subprocess.Popen(preexec_fn=die_with_parent)``: SIGTERM this child when the parent
    thread that started it exits. A no-op where prctl is unavailable (not Linux)."""
    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
    except (OSError, AttributeError):
        pass
