"""Liveness and database check (no auth); with ``qftlab serve``, the state of its engine, rig
emulator and study runner too (``degraded`` while one is not running).

Answered on the event loop from the heartbeat watchdog's last pass, which reached the database on
the run path (its own threads and pool) at most ``FRESH_S`` ago: so /health says whether the lab
can run -- engines can report, the watchdog can judge -- and costs no thread or connection,
however busy the user side is. Without a fresh pass it asks the database itself (run path).
"""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import JSONResponse
from sqlalchemy import text

from backend.api.deps import in_run_path
from backend.core.components import read_components

router = APIRouter(tags=["health"])
FRESH_S = 2.0   # a watchdog pass this recent (every WATCHDOG_INTERVAL, 0.5 s) vouches for the database


@router.get("/health", responses={503: {"description": "the database does not answer"}})
async def health(request: Request):
    from rt_engine import __version__

    wd = request.app.state.watchdog
    if wd.last_ok is None or wd.clock() - wd.last_ok > max(FRESH_S, 4 * wd.interval):
        try:
            await in_run_path(request, lambda session: session.execute(text("SELECT 1")))
        except Exception as exc:  # noqa: BLE001 - reported, not raised
            return JSONResponse({"status": "degraded", "database": f"error: {type(exc).__name__}",
                                 "version": __version__}, status_code=503)
    body = {"status": "ok", "database": "ok", "version": __version__}
    # a small status file the supervisor rewrites every second: one read, no thread, no pool
    comps = read_components(request.app.state.settings.COMPONENTS_FILE)
    if comps is not None:   # the backend itself serves: 200, but says which part is down
        body["components"], running = comps
        if not running:
            body["status"] = "degraded"
    return body
