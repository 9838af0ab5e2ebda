"""The processes a supervisor runs beside the backend (``qftlab serve``: the engine and the rig
emulator), as ``/health`` reports them.

The supervisor writes a small JSON status file (``Settings.COMPONENTS_FILE``; format in
``qftlab/supervisor.py``) on every change and at least every second. This module only reads it:
the backend knows nothing of how the children are run. A file older than `STALE_S` (the
supervisor is gone or stuck) makes every component ``unknown``.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

__all__ = ["read_components", "STALE_S"]

STALE_S = 10.0


def read_components(path: Path | None) -> tuple[dict, bool] | None:
    """``(components, all_running)`` from the status file, or None when no supervisor is
    configured (``path`` None). A missing, unreadable or stale file gives ``({"supervisor": why},
    False)``."""
    if path is None:
        return None
    try:
        doc = json.loads(Path(path).read_text())
        comps = doc["components"]
        age = time.monotonic() - float(doc["updated_mono"])
    except FileNotFoundError:
        return {"supervisor": "no status file yet"}, False
    except (OSError, ValueError, KeyError, TypeError) as exc:
        return {"supervisor": f"unreadable status file: {type(exc).__name__}"}, False
    if not isinstance(comps, dict):
        return {"supervisor": "unreadable status file: components"}, False
    out = {}
    for name, c in comps.items():
        c = c if isinstance(c, dict) else {}
        out[str(name)] = {k: c.get(k) for k in ("state", "pid", "restarts", "last_exit", "since",
                                                  "restart_in_s") if k in c}
    if age > STALE_S:
        for c in out.values():
            c["state"] = "unknown"
        out["supervisor"] = f"not reporting (status {age:.0f} s old)"
        return out, False
    return out, bool(out) and all(c.get("state") == "running" for c in out.values())
