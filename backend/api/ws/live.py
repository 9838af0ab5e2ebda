"""``WS /api/v1/runs/{id}/live?token=...`` (contracts.md §4): status, decimated samples, end.

A late joiner first gets the recent window (≤ LIVE_WINDOW_S, decimated); a run that is final
sends its last status and ``end``, then the server closes. Close codes: 4401 bad token,
4403 not allowed, 4404 unknown run.
"""

from __future__ import annotations

import asyncio
import json

import numpy as np
from fastapi import APIRouter, WebSocket, WebSocketDisconnect
from starlette.concurrency import run_in_threadpool

from backend.api.deps import IdPath
from backend.api.routes.runs import run_status
from backend.crud.runs import iter_chunks
from backend.crud.users import resolve_token
from backend.live import decimation_for, samples_message
from backend.models import Run
from backend.models.runs import FINAL_STATES
from rt_engine.channels import N_CHANNELS

router = APIRouter()


def _load(app, token: str | None, run_id: int):
    with app.state.sessionmaker() as session:
        p = resolve_token(session, token) if token else None
        if p is None:
            return 4401, None
        if p.kind != "user" or "read" not in p.scopes:
            return 4403, None
        run = session.get(Run, run_id)
        if run is None:
            return 4404, None
        return 0, (run_status(run), run.spec.get("dt"), run.n_stored)


def _window_from_db(app, run_id: int, dt: float, n_stored: int, rows: int) -> tuple[int, int, list]:
    """The last ``rows`` display rows of a run from storage (for a feed this process has not seen)."""
    d = decimation_for(dt, app.state.hub.rate_hz)
    first = max(0, n_stored - rows * d)
    first += (-first) % d
    out = []
    with app.state.sessionmaker() as session:
        for ch in iter_chunks(session, run_id, from_row=first):
            a = np.frombuffer(ch.data, dtype="<f8").reshape(-1, N_CHANNELS)
            idx = np.arange(ch.start, ch.start + ch.n)
            m = (idx >= first) & ((idx - first) % d == 0)
            if m.any():
                out.append(a[m])
    data = np.concatenate(out).tolist() if out else []
    return first, d, data


async def _until_disconnect(ws: WebSocket, q: asyncio.Queue) -> None:
    """Wait for the client to go away, then wake the forwarding loop with an empty message."""
    try:
        while (await ws.receive()).get("type") != "websocket.disconnect":
            pass
    except (WebSocketDisconnect, RuntimeError):
        pass
    while True:
        try:
            q.put_nowait("")
            return
        except asyncio.QueueFull:
            q.get_nowait()


@router.websocket("/runs/{run_id}/live")
async def live(ws: WebSocket, run_id: IdPath):
    await ws.accept()
    app = ws.app
    hub = app.state.hub
    code, info = await run_in_threadpool(_load, app, ws.query_params.get("token"), run_id)
    if code:
        msg = {4401: "invalid or missing token", 4403: "needs a viewer token",
               4404: f"run {run_id} not found"}
        await ws.send_text(json.dumps({"type": "error", "code": code, "detail": msg[code]}))
        await ws.close(code=code, reason=msg[code])
        return
    status, dt, _ = info
    q, d, window, had_feed = hub.subscribe(run_id, dt)
    try:
        # status read after subscribing: nothing published from now on is missed
        code, info = await run_in_threadpool(_load, app, ws.query_params.get("token"), run_id)
        status, dt, n_stored = info
        await ws.send_text(json.dumps({"type": "status", **status}))
        sent_until = -1
        if window:
            sent_until = window[-1][0]
            await ws.send_text(samples_message(window[0][0], d, [r for _, r in window]))
        elif not had_feed and n_stored:
            first, d2, data = await run_in_threadpool(_window_from_db, app, run_id, dt, n_stored,
                                                      hub.window_rows(dt))
            if data:
                sent_until = first + (len(data) - 1) * d2
                await ws.send_text(samples_message(first, d2, data))
        if status["state"] in FINAL_STATES:
            await ws.send_text(json.dumps({"type": "end", "state": status["state"]}))
            await ws.close()
            return
        # one task watches for the client going away; this loop only forwards messages
        receiver = asyncio.ensure_future(_until_disconnect(ws, q))
        try:
            while True:
                text = await q.get()
                if not text:      # the client went away
                    return
                if sent_until >= 0 and text.startswith('{"type": "samples"'):
                    m = json.loads(text)
                    last = m["start"] + (len(m["data"]) - 1) * m["decimation"]
                    if last <= sent_until:
                        continue   # already in the window sent at connect
                    sent_until = -1
                await ws.send_text(text)
                if text.startswith('{"type": "end"'):
                    await ws.close()
                    return
        finally:
            receiver.cancel()
    except (WebSocketDisconnect, RuntimeError):
        return
    finally:
        hub.unsubscribe(run_id, q)
