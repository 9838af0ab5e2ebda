"""``WS /api/v1/runs/{id}/live?token=...`` (contracts.md §4): status, decimated samples, end.

A late joiner first gets the recent window (≤ LIVE_WINDOW_S, decimated); a run that is final
sends its last status and ``end``, then the server closes. Close codes: 4401 bad token,
4403 not allowed, 4404 unknown run.
"""

from __future__ import annotations

import asyncio

from fastapi import APIRouter, WebSocket, WebSocketDisconnect
from starlette.concurrency import run_in_threadpool

from backend.api.deps import IdPath
from backend.api.ws.disconnect import until_disconnect
from backend.crud.samples import read_decimated
from backend.crud.users import resolve_token
from backend.live import LiveKind, LiveMessage, decimation_for, run_status
from backend.models import Run
from backend.models.runs import FINAL_STATES

router = APIRouter()


def viewer_code(session, token: str | None) -> int:
    """0 if ``token`` may watch a live feed (a user's token with ``read``), else the close code:
    4401 bad token, 4403 not allowed (also for the study progress feed)."""
    p = resolve_token(session, token) if token else None
    if p is None:
        return 4401
    return 4403 if p.kind != "user" or "read" not in p.scopes else 0


def _load(app, token: str | None, run_id: int):
    with app.state.sessionmaker() as session:
        if code := viewer_code(session, token):
            return code, None
        run = session.get(Run, run_id)
        if run is None:
            return 4404, None
        return 0, (run_status(run), run.spec.get("dt"), run.n_stored)


def _window_from_db(app, run_id: int, dt: float, n_stored: int, rows: int) -> tuple[int, int, list]:
    """The last ``rows`` display rows of a run from storage (for a feed this process has not seen)."""
    d = decimation_for(dt, app.state.hub.rate_hz)
    first = max(0, n_stored - rows * d)
    first += (-first) % d
    with app.state.sessionmaker() as session:
        data = read_decimated(session, run_id, first, None, d).tolist()
    return first, d, data


@router.websocket("/runs/{run_id}/live")
async def live(ws: WebSocket, run_id: IdPath):
    await ws.accept()
    app = ws.app
    hub = app.state.hub
    code, info = await run_in_threadpool(_load, app, ws.query_params.get("token"), run_id)
    if code:
        msg = {4401: "invalid or missing token", 4403: "needs a viewer token",
               4404: f"run {run_id} not found"}
        await ws.send_text(LiveMessage.error(code, msg[code]).text)
        await ws.close(code=code, reason=msg[code])
        return
    status, dt, _ = info
    q, d, window, had_feed = hub.subscribe(run_id, dt)
    try:
        # status read after subscribing: nothing published from now on is missed
        code, info = await run_in_threadpool(_load, app, ws.query_params.get("token"), run_id)
        status, dt, n_stored = info
        await ws.send_text(LiveMessage.status(status).text)
        sent_until = -1
        if window:
            sent_until = window[-1][0]
            await ws.send_text(LiveMessage.samples(window[0][0], d, [r for _, r in window]).text)
        elif not had_feed and n_stored:
            first, d2, data = await run_in_threadpool(_window_from_db, app, run_id, dt, n_stored,
                                                      hub.window_rows(dt))
            if data:
                sent_until = first + (len(data) - 1) * d2
                await ws.send_text(LiveMessage.samples(first, d2, data).text)
        if status["state"] in FINAL_STATES:
            await ws.send_text(LiveMessage.end(status["state"]).text)
            await ws.close()
            return
        # one task watches for the client going away; this loop only forwards messages
        receiver = asyncio.ensure_future(until_disconnect(ws, q))
        try:
            while True:
                msg: LiveMessage | None = await q.get()
                if msg is None:      # the client went away
                    return
                if sent_until >= 0 and msg.kind is LiveKind.samples:
                    if msg.last_row is not None and msg.last_row <= sent_until:
                        continue   # already in the window sent at connect
                    sent_until = -1
                await ws.send_text(msg.text)
                if msg.kind is LiveKind.end:
                    await ws.close()
                    return
        finally:
            receiver.cancel()
    except (WebSocketDisconnect, RuntimeError):
        return
    finally:
        hub.unsubscribe(run_id, q)
