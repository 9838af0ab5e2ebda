"""The engine API (contracts.md §3): engine tokens only."""

from __future__ import annotations

import numpy as np
from fastapi import APIRouter, Query, Request, Response
from starlette.concurrency import run_in_threadpool

from backend.api.deps import MAX_ID, EngineDep, HubDep, IdPath, SessionDep
from backend.api.routes.runs import run_status
from backend.crud import engines as crud
from backend.crud.errors import Conflict, Forbidden
from backend.crud.rigs import merged_limits
from backend.crud.runs import store_late_samples
from backend.models import RunState
from backend.schemas.lab import (
    AbortAnswer,
    ClaimAnswer,
    ClaimRecord,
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
def register(session: SessionDep, p: EngineDep, body: EngineRegister):
    eng = crud.register(session, body.name, [r.model_dump() for r in body.rigs], p.token.id,
                        f"engine:{body.name}")
    return EngineRegistered(engine_id=eng.id)


@router.post("/claim", response_model=ClaimAnswer, responses={204: {"description": "nothing to run"}})
def claim(request: Request, session: SessionDep, p: EngineDep, body: EngineClaim):
    eng = crud.own_engine(session, body.engine_id, p.token.id)
    got = crud.claim(session, eng, _actor(p, eng), body.claim_key)
    if got is None:
        return Response(status_code=204)
    run, rec = got
    request.app.state.watchdog.touch(run.id)
    # the lab's own limits for this rig tighten the experiment's (the engine bounds both by the
    # rig's hard limits); the stored spec stays as the user queued it
    spec = {**run.spec, "limits": merged_limits(session, run.rig, run.spec.get("limits"))}
    return ClaimAnswer(run_id=run.id, spec=spec,
                       record=ClaimRecord(name=rec.name, dt=rec.dt,
                                          accel_g=np.frombuffer(rec.accel_g, dtype="<f8").tolist()))


@router.post("/heartbeat", response_model=AbortAnswer)
def heartbeat(request: Request, session: SessionDep, hub: HubDep, p: EngineDep, body: EngineHeartbeat):
    eng = crud.own_engine(session, body.engine_id, p.token.id)
    abort, reason, run = crud.heartbeat(session, eng, body.run_id, body.progress, body.step, p.token.id)
    if run is not None:
        request.app.state.watchdog.touch(run.id)
        hub.publish_status(run.id, run_status(run))
    return AbortAnswer(abort=abort, reason=reason)


@router.post("/runs/{run_id}/start")
def start(request: Request, session: SessionDep, hub: HubDep, p: EngineDep, run_id: IdPath,
          body: EngineStart):
    run = crud.own_run(session, run_id, p.token.id)
    run = crud.start(session, run, body.snapshot, body.n_steps, body.channels, _actor(p))
    request.app.state.watchdog.touch(run.id)
    hub.publish_status(run.id, run_status(run))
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

    def work():
        with request.app.state.sessionmaker() as session:
            run = crud.own_run(session, run_id, p.token.id)
            if engine_id is not None and run.engine_id != engine_id:
                raise Forbidden(f"run {run_id} was claimed by engine {run.engine_id}, not engine {engine_id}")
            rows = crud.parse_samples(start, body)
            if run.state != RunState.running.value:
                stored_until = store_late_samples(session, run, start, rows, _actor(p), resume)
                return stored_until, True, run.reason or f"run is {run.state}", False
            if resume:   # a restarted engine never writes into a run that still looks alive
                raise Conflict(f"run {run_id} is still running: resumed samples are taken once its "
                               f"heartbeat timeout has failed it")
            hub.publish_samples(run_id, start, rows, run.spec.get("dt"))   # viewers first, then storage
            abort, reason = crud._abort_answer(run)
            stored_until = crud.store_samples(session, run, start, rows)
            return stored_until, abort, reason, True

    stored_until, abort, reason, alive = await run_in_threadpool(work)
    if alive:
        request.app.state.watchdog.touch(run_id)
    return SamplesAnswer(abort=abort, reason=reason, stored_until=stored_until)


@router.post("/runs/{run_id}/finish")
def finish(request: Request, session: SessionDep, hub: HubDep, p: EngineDep, run_id: IdPath,
           body: EngineFinish):
    run = crud.own_run(session, run_id, p.token.id)
    run = crud.finish(session, run, body, _actor(p))
    hub.publish_end(run.id, run_status(run))
    return {}
