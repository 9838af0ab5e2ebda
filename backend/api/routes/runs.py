"""Runs: the queue and the results (list, get, cancel, abort, approve, reorder, indices, signals)."""

from __future__ import annotations

import re
from datetime import UTC, datetime
from typing import Literal

from fastapi import APIRouter, Query, Request, Response
from fastapi.responses import StreamingResponse

from backend.api.deps import MAX_ID, CommandsDep, CurrentUser, HubDep, IdPath, OperatorDep, SessionDep
from backend.api.responses import json_response
from backend.crud.annotations import annotate
from backend.crud.errors import Invalid, NotFound
from backend.crud.reruns import rerun
from backend.crud.runs import abort_run, approve_run, cancel_run, get_indices, get_run, list_runs, reorder_run
from backend.crud.samples import chunks_after, read_decimated
from backend.csv_export import (
    BLOCK_ROWS,
    indices_csv_rows,
    parse_channels,
    signal_csv_block,
    signal_csv_header,
)
from backend.exports.tables import provenance, run_stem
from backend.live import run_status
from backend.models import RunState
from backend.schemas.common import TAG_PATTERN, NotesTagsPatch
from backend.schemas.runs import (
    IndicesPublic,
    RerunPublic,
    RunAbort,
    RunDetail,
    RunPublic,
    RunReorder,
    RunRerun,
    RunsPublic,
)
from rt_engine.core.channels import CHANNEL_INDEX

router = APIRouter(prefix="/runs", tags=["runs"])
STATES = [s.value for s in RunState]


@router.get("", response_model=RunsPublic)
def read_runs(session: SessionDep, p: CurrentUser,
              state: str | None = Query(None, max_length=200, description="comma list, e.g. queued,running"),
              record: str | None = Query(None, max_length=100),
              controller: str | None = Query(None, max_length=32),
              rig: str | None = Query(None, max_length=100),
              experiment_id: int | None = Query(None, ge=1, le=MAX_ID),
              order: Literal["newest", "queue"] = Query("newest", description="newest first, or queue order"),
              skip: int = Query(0, ge=0, le=10**9), limit: int = Query(100, ge=1, le=1000),
              q: str | None = Query(None, max_length=200, description="in the experiment's name or notes or "
                                    "the run's notes, case-insensitive"),
              tag: str | None = Query(None, max_length=500, description="comma list: runs carrying every "
                                      "tag (on the run or its experiment)"),
              since: datetime | None = Query(None, description="created at or after (ISO 8601; naive = UTC)"),
              until: datetime | None = Query(None, description="created at or before")):
    states = [s.strip() for s in state.split(",") if s.strip()] if state else None
    if states and (bad := [s for s in states if s not in STATES]):
        raise Invalid(("query", "state"), f"unknown state(s) {bad}; known: {','.join(STATES)}")
    tags = [t.strip().lower() for t in tag.split(",") if t.strip()] if tag else None
    if tags and (bad := [t for t in tags if not re.match(TAG_PATTERN, t)]):
        raise Invalid(("query", "tag"), f"bad tag(s) {bad}: each 1-32 characters of a-z 0-9 _ . : + -")
    rows, count = list_runs(session, states=states, record=record, controller=controller, rig=rig,
                            experiment_id=experiment_id, skip=skip, limit=limit, order=order,
                            q=(q or "").strip() or None, tags=tags, since=_utc(since), until=_utc(until))
    body = RunsPublic(data=[RunPublic.model_validate(r) for r in rows], count=count)
    # already validated: skip FastAPI's second pass over the response (the busiest read route)
    return Response(body.model_dump_json(), media_type="application/json")


def _utc(t: datetime | None) -> datetime | None:
    """Stored times are naive UTC."""
    return t.astimezone(UTC).replace(tzinfo=None) if t is not None and t.tzinfo is not None else t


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
    d.provenance = provenance(run.snapshot)
    return d


@router.patch("/{run_id}", response_model=RunPublic)
def patch_run(session: SessionDep, p: CurrentUser, run_id: IdPath, body: NotesTagsPatch):
    """Edit a run's notes and/or tags (operator, admin, or the run's submitter); audited."""
    return annotate(session, "run", run_id, body.notes, body.tags, p)


@router.post("/{run_id}/rerun", response_model=RerunPublic, status_code=201)
def rerun_run(session: SessionDep, p: OperatorDep, run_id: IdPath, body: RunRerun | None = None):
    """Queue the run's spec again, unchanged, as a new run of a new experiment ("rerun of #id");
    a hardware run passes the same envelope check as POST /experiments (422 otherwise); audited."""
    body = body or RunRerun()
    exp, run = rerun(session, run_id, p.actor, p.user_id, body.name, body.priority)
    return RerunPublic(source_run_id=run_id, experiment_id=exp.id, run_id=run.id, name=exp.name)


@router.post("/{run_id}/cancel", response_model=RunPublic)
def cancel(session: SessionDep, hub: HubDep, p: OperatorDep, run_id: IdPath):
    """Cancel a queued run (409 if it is not queued)."""
    run = cancel_run(session, run_id, p.actor, p.user_id)
    hub.publish_end(run.id, run_status(run))
    return run


@router.post("/{run_id}/abort", response_model=RunPublic)
def abort(request: Request, session: SessionDep, hub: HubDep, commands: CommandsDep, p: OperatorDep,
          run_id: IdPath, body: RunAbort | None = None):
    """E-stop a running run: its engine is told at once on its command channel (else in the reply
    to its next samples POST) and stops within one step of hearing it (409 if not running)."""
    run = abort_run(session, run_id, (body or RunAbort()).reason, p.actor, p.user_id)
    commands.push_estop(run.engine_id, run.id, run.reason)
    hub.publish_status(run.id, run_status(run))
    request.app.state.notifier.estop(run.id)     # webhooks: enqueued, delivered off this path
    return run


@router.post("/{run_id}/approve", response_model=RunPublic)
def approve(session: SessionDep, p: OperatorDep, run_id: IdPath):
    """The two-person rule: an operator other than the submitter approves a queued run (403 for
    the submitter, 409 unless queued or if already approved). On a rig whose settings have
    ``two_person``, a hardware run is claimed only once approved."""
    return approve_run(session, run_id, p.actor, p.user_id)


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
    """Every stored sample (or every ``decimate``-th), streamed, header ``name [unit]``.

    No connection is held for the download: each block of rows is read with a short session of
    its own and formatted in one of the bulk threads (``BULK_THREADS`` per process:
    more downloads take turns block by block; chunks never change once stored).
    """
    stem = run_stem(get_run(session, run_id))
    names = _channels(channels)
    session.close()          # the request's connection goes back to the pool now, not after the download
    app = request.app
    return StreamingResponse(_csv_stream(app, run_id, names, decimate), media_type="text/csv",
                             headers={"Content-Disposition": f'attachment; filename="{stem}.csv"'})


async def _csv_stream(app, run_id: int, names: list[str], decimate: int):
    yield signal_csv_header(names)
    after = -1
    while after is not None:
        block, after = await app.state.bulk.run(_csv_block, app.state.sessionmaker, run_id, after, names,
                                                decimate)
        if block:
            yield block


def _csv_block(sessionmaker, run_id: int, after: int, names, decimate) -> tuple[bytes, int | None]:
    """The CSV of the chunks after row ``after`` (about BLOCK_ROWS rows) and the last chunk start
    read, or None at the end."""
    with sessionmaker() as session:
        chunks = list(chunks_after(session, run_id, after, max_rows=BLOCK_ROWS))
    if not chunks:
        return b"", None
    return signal_csv_block(chunks, names, decimate), chunks[-1].start


@router.get("/{run_id}/signals")
def signals_json(session: SessionDep, p: CurrentUser, run_id: IdPath,
                 channels: str | None = Query(None, max_length=2000),
                 start: int = Query(0, ge=0, le=MAX_ID), stop: int | None = Query(None, ge=0, le=MAX_ID),
                 max_points: int = Query(5000, ge=10, le=200000)):
    """Stored rows ``start``..``stop`` for plotting, decimated to at most ``max_points`` rows:
    ``{"start", "decimation", "channels", "data": [[row], ...], "stored_until"}`` (the WS samples shape).
    Non-finite values (a run that diverged) are ``null``."""
    run = get_run(session, run_id)
    names = _channels(channels)
    stop = run.n_stored if stop is None else stop
    span = max(0, stop - start)
    d = max(1, -(-span // max_points))
    cols = [CHANNEL_INDEX[c] for c in names]
    first = start + ((-start) % d)
    data = read_decimated(session, run_id, first, stop, d, cols)
    # rendered in this worker thread, not by FastAPI on the event loop; non-finite as null
    return json_response({"start": first, "decimation": d, "channels": names, "data": data,
                          "stored_until": run.stored_until})
