"""Runs: the queue and the results (list, get, cancel, abort, reorder, indices, signals)."""

from __future__ import annotations

from typing import Literal

import numpy as np
from fastapi import APIRouter, Query, Request, Response
from fastapi.responses import StreamingResponse

from backend.api.deps import MAX_ID, CurrentUser, HubDep, IdPath, OperatorDep, SessionDep
from backend.crud.errors import Invalid, NotFound
from backend.crud.runs import abort_run, cancel_run, get_indices, get_run, iter_chunks, list_runs, reorder_run
from backend.csv_export import indices_csv_rows, parse_channels, signal_csv
from backend.models import RunState
from backend.schemas.runs import IndicesPublic, RunAbort, RunDetail, RunPublic, RunReorder, RunsPublic
from rt_engine.channels import CHANNEL_INDEX, N_CHANNELS

router = APIRouter(prefix="/runs", tags=["runs"])
STATES = [s.value for s in RunState]


def run_status(run) -> dict:
    return {"state": run.state, "progress": run.progress, "step": run.step, "n_steps": run.n_steps,
            "reason": run.reason, "run_id": run.id}


@router.get("", response_model=RunsPublic)
def read_runs(session: SessionDep, p: CurrentUser,
              state: str | None = Query(None, max_length=200, description="comma list, e.g. queued,running"),
              record: str | None = Query(None, max_length=100),
              controller: str | None = Query(None, max_length=32),
              rig: str | None = Query(None, max_length=100),
              experiment_id: int | None = Query(None, ge=1, le=MAX_ID),
              order: Literal["newest", "queue"] = Query("newest", description="newest first, or queue order"),
              skip: int = Query(0, ge=0, le=10**9), limit: int = Query(100, ge=1, le=1000)):
    states = [s.strip() for s in state.split(",") if s.strip()] if state else None
    if states and (bad := [s for s in states if s not in STATES]):
        raise Invalid(("query", "state"), f"unknown state(s) {bad}; known: {','.join(STATES)}")
    rows, count = list_runs(session, states=states, record=record, controller=controller, rig=rig,
                            experiment_id=experiment_id, skip=skip, limit=limit, order=order)
    body = RunsPublic(data=[RunPublic.model_validate(r) for r in rows], count=count)
    # already validated: skip FastAPI's second pass over the response (the busiest read route)
    return Response(body.model_dump_json(), media_type="application/json")


def _ids(ids: str) -> list[int]:
    try:
        out = [int(x) for x in ids.split(",") if x.strip()]
    except ValueError:
        raise Invalid(("query", "ids"), "must be a comma list of run ids, e.g. 1,2,3") from None
    if not out or len(out) > 1000:
        raise Invalid(("query", "ids"), "give 1..1000 run ids")
    return out


@router.get("/indices.csv", response_class=StreamingResponse,
            responses={200: {"content": {"text/csv": {}}}})
def indices_csv(session: SessionDep, p: CurrentUser, ids: str = Query(..., max_length=10000)):
    """Table-2 style CSV of many runs' indices (unknown ids: 404)."""
    id_list = _ids(ids)
    runs = [get_run(session, i) for i in id_list]
    body = "".join(indices_csv_rows((r, get_indices(session, r.id)) for r in runs))
    return StreamingResponse(iter([body.encode()]), media_type="text/csv",
                             headers={"Content-Disposition": 'attachment; filename="indices.csv"'})


@router.get("/{run_id}", response_model=RunDetail)
def read_run(session: SessionDep, p: CurrentUser, run_id: IdPath):
    run = get_run(session, run_id)
    d = RunDetail.model_validate(run)
    d.indices = get_indices(session, run_id)
    return d


@router.post("/{run_id}/cancel", response_model=RunPublic)
def cancel(session: SessionDep, hub: HubDep, p: OperatorDep, run_id: IdPath):
    """Cancel a queued run (409 if it is not queued)."""
    run = cancel_run(session, run_id, p.actor, p.user_id)
    hub.publish_end(run.id, run_status(run))
    return run


@router.post("/{run_id}/abort", response_model=RunPublic)
def abort(session: SessionDep, hub: HubDep, p: OperatorDep, run_id: IdPath, body: RunAbort | None = None):
    """E-stop a running run: the engine stops within one step of hearing it (409 if not running)."""
    run = abort_run(session, run_id, (body or RunAbort()).reason, p.actor, p.user_id)
    hub.publish_status(run.id, run_status(run))
    return run


@router.post("/{run_id}/reorder", response_model=RunPublic)
def reorder(session: SessionDep, p: OperatorDep, run_id: IdPath, body: RunReorder):
    """Set a queued run's priority (higher runs first; ties by id)."""
    return reorder_run(session, run_id, body.priority, p.actor, p.user_id)


@router.get("/{run_id}/indices", response_model=IndicesPublic)
def read_indices(session: SessionDep, p: CurrentUser, run_id: IdPath):
    run = get_run(session, run_id)
    ind = get_indices(session, run_id)
    if ind is None:
        raise NotFound(f"run {run_id} has no indices yet (state {run.state})")
    return IndicesPublic(run_id=run_id, state=run.state, indices=ind)


def _channels(channels: str | None) -> list[str]:
    try:
        return parse_channels(channels)
    except ValueError as exc:
        raise Invalid(("query", "channels"), str(exc)) from None


@router.get("/{run_id}/signals.csv", response_class=StreamingResponse,
            responses={200: {"content": {"text/csv": {}}}})
def signals_csv(request: Request, session: SessionDep, p: CurrentUser, run_id: IdPath,
                channels: str | None = Query(None, max_length=2000, description="comma list; default all"),
                decimate: int = Query(1, ge=1, le=100000)):
    """Every stored sample (or every ``decimate``-th), streamed, header ``name [unit]``."""
    get_run(session, run_id)
    names = _channels(channels)
    stream_session = request.app.state.sessionmaker()

    def gen():
        try:
            yield from signal_csv(iter_chunks(stream_session, run_id), names, decimate)
        finally:
            stream_session.close()

    return StreamingResponse(gen(), media_type="text/csv",
                             headers={"Content-Disposition": f'attachment; filename="run-{run_id}.csv"'})


@router.get("/{run_id}/signals")
def signals_json(session: SessionDep, p: CurrentUser, run_id: IdPath,
                 channels: str | None = Query(None, max_length=2000),
                 start: int = Query(0, ge=0, le=MAX_ID), stop: int | None = Query(None, ge=0, le=MAX_ID),
                 max_points: int = Query(5000, ge=10, le=200000)):
    """Stored rows ``start``..``stop`` for plotting, decimated to at most ``max_points`` rows:
    ``{"start", "decimation", "channels", "data": [[row], ...], "stored_until"}`` (the WS samples shape)."""
    run = get_run(session, run_id)
    names = _channels(channels)
    stop = run.n_stored if stop is None else stop
    span = max(0, stop - start)
    d = max(1, -(-span // max_points))
    cols = [CHANNEL_INDEX[c] for c in names]
    first = start + ((-start) % d)
    out = []
    for ch in iter_chunks(session, run_id, from_row=start):
        if ch.start >= stop:
            break
        a = np.frombuffer(ch.data, dtype="<f8").reshape(-1, N_CHANNELS)
        idx = np.arange(ch.start, ch.start + ch.n)
        m = (idx >= start) & (idx < stop) & ((idx - first) % d == 0)
        if m.any():
            out.append(a[m][:, cols])
    data = np.concatenate(out).tolist() if out else []
    return {"start": first, "decimation": d, "channels": names, "data": data,
            "stored_until": run.stored_until}
