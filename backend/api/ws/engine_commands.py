"""``WS /api/v1/engine/commands?engine_id=N`` (contracts.md §3a): the engine's command channel.

The engine keeps this open (bearer engine token in the ``Authorization`` header, the same
dependency as every engine call) and the backend pushes commands on it the moment they are
issued: ``{"type": "estop", "run_id", "reason"}``. On connect the backend first sends
``{"type": "hello", "engine_id", "queue": {...}}`` and an ``estop`` for each of the engine's
running runs already flagged aborted (an e-stop issued while the channel was down). Close
codes: 4403 another token's engine, 4404 unknown engine.
"""

from __future__ import annotations

import asyncio
import json

from fastapi import APIRouter, Query, WebSocket, WebSocketDisconnect
from sqlalchemy import select
from starlette.concurrency import run_in_threadpool

from backend.api.deps import MAX_ID, EngineWsDep, SessionDep
from backend.api.ws.disconnect import until_disconnect
from backend.crud import engines as crud
from backend.crud.errors import CrudError, NotFound
from backend.crud.queue import get_queue
from backend.engine_commands import estop_message
from backend.models import Run, RunState
from backend.schemas.queue import QueuePublic

router = APIRouter(tags=["engine"])


def _catch_up(session, engine_id: int, token_id: int) -> tuple[str, list[str]]:
    """The hello message and the e-stops already pending for this engine's running runs."""
    crud.own_engine(session, engine_id, token_id)
    queue = QueuePublic.model_validate(get_queue(session)).model_dump(mode="json")
    flagged = session.execute(select(Run.id, Run.reason).where(
        Run.engine_id == engine_id, Run.state == RunState.running.value, Run.abort_requested.is_(True))).all()
    session.close()   # the channel lives long: give the connection back to the pool now
    hello = json.dumps({"type": "hello", "engine_id": engine_id, "queue": queue})
    return hello, [estop_message(rid, reason) for rid, reason in flagged]


@router.websocket("/engine/commands")
async def commands(ws: WebSocket, session: SessionDep, p: EngineWsDep,
                   engine_id: int = Query(..., ge=1, le=MAX_ID, description="the engine's registered id")):
    hub = ws.app.state.commands
    await ws.accept()
    q = hub.subscribe(engine_id)   # before the catch-up read: nothing pushed from now on is missed
    try:
        try:
            hello, pending = await run_in_threadpool(_catch_up, session, engine_id, p.token.id)
        except CrudError as exc:
            code = 4404 if isinstance(exc, NotFound) else 4403
            await ws.send_text(json.dumps({"type": "error", "code": code, "detail": str(exc)}))
            await ws.close(code=code, reason=str(exc)[:120])
            return
        await ws.send_text(hello)
        for text in pending:
            await ws.send_text(text)
        receiver = asyncio.ensure_future(until_disconnect(ws, q))
        try:
            while True:
                text = await q.get()
                if not text:   # the engine went away
                    return
                await ws.send_text(text)
        finally:
            receiver.cancel()
    except (WebSocketDisconnect, RuntimeError):
        return
    finally:
        hub.unsubscribe(engine_id, q)
