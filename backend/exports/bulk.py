"""Bulk work (exports, reports) off the event loop and the request pool.

The app's bulk pool (``app.state.bulk``, where main has one) runs it; otherwise a thread of
anyio's pool behind a limiter of ``SLOTS``, so at most that many exports build at once.
"""

from __future__ import annotations

import anyio
from anyio import to_thread

__all__ = ["run_bulk", "SLOTS"]

SLOTS = 2


async def run_bulk(app, fn, *args):
    pool = getattr(app.state, "bulk", None)
    if pool is not None:
        return await pool.run(fn, *args)
    limiter = getattr(app.state, "export_limiter", None)
    if limiter is None:
        limiter = app.state.export_limiter = anyio.CapacityLimiter(SLOTS)
    return await to_thread.run_sync(fn, *args, limiter=limiter)
