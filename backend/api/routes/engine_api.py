"""The engine API (contracts.md §3): engine tokens only.

Every call runs on the run path (`backend.api.deps.in_run_path`: threads and a connection pool of
its own), so user traffic -- viewers, downloads, pollers -- cannot starve an engine's samples,
heartbeats or finish. An engine token is bound to one engine; a run's calls are taken only from
the engine that claimed it (403 otherwise).
"""

from __future__ import annotations

import numpy as np
from fastapi import APIRouter, Query, Request, Response

from backend.api.deps import MAX_ID, EngineDep, IdPath, in_run_path
from backend.api.responses import json_response
from backend.crud import engines as crud
from backend.crud.errors import Conflict, Forbidden
from backend.crud.rigs import merged_limits
from backend.crud.samples import parse_samples, store_late_samples, store_samples
from backend.live import run_status
from backend.models import RunState
from backend.schemas.lab import (
    AbortAnswer,
    ClaimAnswer,
    EngineClaim,
    EngineFinish,
    EngineHeartbeat,
    EngineRegister,
    EngineRegistered,
    EngineStart,
    SamplesAnswer,
)

router = APIRouter(prefix="/engine", tags=["engine"])


def _actor(p, eng=None) -> str:
    return f"engine:{eng.name}" if eng is not None else p.actor


@router.post("/register", response_model=EngineRegistered)
async def register(request: Request, p: EngineDep, body: EngineRegister):
    """Register (or re-register) this token's engine and the rigs it drives. A token is bound to
    one engine name (the one it was issued for, or the first it registers): 403 for another."""
    rigs = [r.model_dump() for r in body.rigs]

    def work(session):
        return crud.register(session, body.name, rigs, p.token.id, f"engine:{body.name}").id

    return EngineRegistered(engine_id=await in_run_path(request, work))


@router.post("/claim", response_model=ClaimAnswer, responses={204: {"description": "nothing to run"}})
async def claim(request: Request, p: EngineDep, body: EngineClaim):
    def work(session):
        eng = crud.own_engine(session, body.engine_id, p.token.id)
        got = crud.claim(session, eng, _actor(p, eng), body.claim_key)
        if got is None:
            return None
        run, rec = got
        request.app.state.watchdog.touch(run.id)
        request.app.state.running.running(eng.id, run.id)   # for the e-stop's push before any read
        # the lab's own limits for this rig tighten the experiment's (the engine bounds both by the
        # rig's hard limits); the stored spec stays as the user queued it
        spec = {**run.spec, "limits": merged_limits(session, run.rig, run.spec.get("limits"))}
        accel = np.frombuffer(rec.accel_g, dtype="<f8")
        # rendered here, off the event loop: an uploaded record can hold a million samples
        return json_response({"run_id": run.id, "spec": spec,
                              "record": {"name": rec.name, "dt": rec.dt, "accel_g": accel}})

    answer = await in_run_path(request, work)
    return Response(status_code=204) if answer is None else answer


@router.post("/heartbeat", response_model=AbortAnswer)
async def heartbeat(request: Request, p: EngineDep, body: EngineHeartbeat):
    def work(session):
        eng = crud.own_engine(session, body.engine_id, p.token.id)
        abort, reason, run = crud.heartbeat(session, eng, body.run_id, body.progress, body.step, p.token.id)
        return abort, reason, (run.id, run_status(run)) if run is not None else None

    abort, reason, status = await in_run_path(request, work)
    if status is not None:
        request.app.state.watchdog.touch(status[0])
        request.app.state.hub.publish_status(*status)
    return AbortAnswer(abort=abort, reason=reason)


@router.post("/runs/{run_id}/start")
async def start(request: Request, p: EngineDep, run_id: IdPath, body: EngineStart):
    def work(session):
        run = crud.own_run(session, run_id, p.token.id)
        run = crud.start(session, run, body.snapshot, body.n_steps, body.channels, _actor(p))
        return run_status(run)

    status = await in_run_path(request, work)
    request.app.state.watchdog.touch(run_id)
    request.app.state.hub.publish_status(run_id, status)
    return {}


@router.post("/runs/{run_id}/samples", response_model=SamplesAnswer,
             openapi_extra={"requestBody": {"required": True, "content": {"application/octet-stream": {
                 "schema": {"type": "string", "format": "binary"}}}}})
async def samples(request: Request, p: EngineDep, run_id: IdPath,
                  start: int = Query(..., ge=0, le=MAX_ID, description="row index of the first row"),
                  engine_id: int | None = Query(None, ge=1, le=MAX_ID,
                                                description="the sending engine; if given, it must be the "
                                                            "engine that claimed the run"),
                  resume: bool = Query(False, description="rows an engine recovers from its spill file "
                                                          "after a restart: refused (409) while the run is "
                                                          "still running")):
    """Raw little-endian float64 rows (n x N_CHANNELS); idempotent by ``start``.

    A run the heartbeat watchdog failed still takes the rows its engine had not sent (the state
    stays ``failed``; the reason and telemetry count them); any other final run refuses rows (409).
    """
    body = await request.body()
    hub = request.app.state.hub

    def work(session):
        run = crud.own_run(session, run_id, p.token.id)
        if engine_id is not None and run.engine_id != engine_id:
            raise Forbidden(f"run {run_id} was claimed by engine {run.engine_id}, not engine {engine_id}")
        rows = parse_samples(start, body)
        if run.state != RunState.running.value:
            stored_until = store_late_samples(session, run, start, rows, _actor(p), resume)
            return stored_until, True, run.reason or f"run is {run.state}", False
        if resume:   # a restarted engine never writes into a run that still looks alive
            raise Conflict(f"run {run_id} is still running: resumed samples are taken once its "
                           f"heartbeat timeout has failed it")
        hub.publish_samples(run_id, start, rows, run.spec.get("dt"))   # viewers first, then storage
        abort, reason = crud.abort_answer(run)
        request.app.state.running.running(run.engine_id, run_id)   # e.g. after a backend restart
        stored_until = store_samples(session, run, start, rows)
        return stored_until, abort, reason, True

    stored_until, abort, reason, alive = await in_run_path(request, work)
    if alive:
        request.app.state.watchdog.touch(run_id)
    return SamplesAnswer(abort=abort, reason=reason, stored_until=stored_until)


@router.post("/runs/{run_id}/finish")
async def finish(request: Request, p: EngineDep, run_id: IdPath, body: EngineFinish):
    def work(session):
        run = crud.own_run(session, run_id, p.token.id)
        status = run_status(crud.finish(session, run, body, _actor(p)))
        request.app.state.running.ended(run.engine_id, run_id)
        return status

    status = await in_run_path(request, work)
    request.app.state.hub.publish_end(run_id, status)
    return {}
