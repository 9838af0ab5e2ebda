"""The lab queue's state: read it (anyone signed in), e-stop, pause, arm (operators)."""

from __future__ import annotations

import time

from fastapi import APIRouter, Request
from starlette.concurrency import run_in_threadpool

from backend.api.deps import (
    CurrentUser,
    OperatorDep,
    SessionDep,
    TokenDep,
    principal_of,
    remember_operator,
    require_role,
)
from backend.api.routes.runs import run_status
from backend.crud import queue as crud
from backend.crud.errors import Invalid
from backend.schemas.queue import QueueArm, QueueEstop, QueueEstopAnswer, QueuePause, QueuePublic

router = APIRouter(prefix="/queue", tags=["queue"])
_operator = require_role("operator")


@router.get("", response_model=QueuePublic)
def read_queue(session: SessionDep, p: CurrentUser):
    """``armed`` (runs are claimed), ``paused`` (the current run finishes, nothing new starts) or
    ``held`` (after an e-stop: nothing starts until an operator re-arms)."""
    return crud.get_queue(session)


@router.post("/estop", response_model=QueueEstopAnswer)
async def estop(request: Request, token: TokenDep, body: QueueEstop | None = None):
    """EMERGENCY STOP, one call: hold the queue and abort every running run. Each run's engine is
    told at once on its command channel (else in the reply to its next samples POST) and stops
    within one step of hearing it; no run is claimed until the queue is armed again (operator)."""
    route_ns = time.monotonic_ns()   # carried to the engine's telemetry (bench_estop's breakdown)
    state = request.app.state
    reason = (body or QueueEstop()).reason or "e-stop"
    # On the event loop, without a hop to the thread pool (each hop waits for a thread and the
    # interpreter lock), the push to the engines' channels, which this loop delivers as soon as
    # this route awaits. Who asks and what runs where: from memory when known -- a token this
    # process verified as an operator's within 30 s, the runs the engine routes saw claimed
    # (backend/estop_fast.py: the reads took 3-8 ms p50/p90, up to 23 ms, beside sample
    # inserts) -- else read here; the transaction below reads the running runs again and tells
    # any engine not told yet.
    known = state.operator_tokens.lookup(token)
    if known is not None:
        actor, user_id = known
        told = state.running.pairs()
    else:
        with state.sessionmaker() as session:
            p = _operator(principal_of(session, token))
            remember_operator(request, token, p)
            actor, user_id = p.actor, p.user_id
            told = crud.running_runs(session)
    why = crud.estop_reason(reason, actor)
    for run_id, engine_id in told:
        state.commands.push_estop(engine_id, run_id, why, route_ns)

    def tell_late(runs):
        for run_id, engine_id, late_why in runs:
            state.commands.push_estop(engine_id, run_id, late_why)

    def record():   # the lock and the writes may wait: in the thread pool
        with state.sessionmaker() as session:
            row, runs = crud.estop(session, actor, user_id, reason, told=told, notify=tell_late)
            for run in runs:
                state.hub.publish_status(run.id, run_status(run))
                state.notifier.estop(run.id)     # webhooks: enqueued, delivered off this path
            return QueueEstopAnswer(**QueuePublic.model_validate(row).model_dump(),
                                    aborted_runs=[r.id for r in runs])

    return await run_in_threadpool(record)


@router.post("/pause", response_model=QueuePublic)
def pause(session: SessionDep, p: OperatorDep, body: QueuePause | None = None):
    """The running run finishes; nothing new starts. 409 while held (only arming leaves held)."""
    return crud.pause(session, p.actor, p.user_id, (body or QueuePause()).reason)


@router.post("/arm", response_model=QueuePublic)
def arm(session: SessionDep, p: OperatorDep, body: QueueArm | None = None):
    """Engines claim queued runs again. ``reason`` is required (why it is safe to run again)."""
    if body is None:
        raise Invalid(("body", "reason"), "required: say why the queue may run again")
    return crud.arm(session, p.actor, p.user_id, body.reason)
