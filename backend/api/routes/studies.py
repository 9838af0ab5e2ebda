"""Studies: post one (operator), list, read with progress/ETA, cancel, its cases (paged,
filtered, sorted by any index; CSV), its summary per group of grid values."""

from __future__ import annotations

import asyncio
import csv
import io
import math
from typing import Literal

from fastapi import APIRouter, Query, Request, WebSocket, WebSocketDisconnect
from fastapi.responses import StreamingResponse
from sqlalchemy import select
from starlette.concurrency import run_in_threadpool

from backend.api.deps import CurrentUser, IdPath, OperatorDep, SessionDep
from backend.api.ws.disconnect import until_disconnect
from backend.api.ws.live import viewer_code
from backend.crud import studies as crud
from backend.crud import studies_live, studies_runs
from backend.crud.errors import Invalid
from backend.models import StudyCase, StudyState
from backend.models.studies import INDEX_COLUMNS
from backend.schemas.studies import (
    CaseRunAnswer,
    CaseRunIn,
    StudiesPublic,
    StudyCaseDetail,
    StudyCasesPublic,
    StudyCreate,
    StudyPublic,
    StudySignalsAnswer,
    StudySignalsIn,
)

router = APIRouter(prefix="/studies", tags=["studies"])
STATES = [s.value for s in StudyState]
SortKey = Literal["index", *INDEX_COLUMNS]   # noqa: F821 - a Literal of the index names


@router.post("", response_model=StudyPublic, status_code=201)
def create(session: SessionDep, p: OperatorDep, body: StudyCreate):
    """Queue a study (docs/studies.md). 422 naming the field for a bad spec, an unknown record
    or design, or more cases than one study may have."""
    return crud.study_public(crud.create_study(session, body, p.actor, p.user_id))


@router.get("", response_model=StudiesPublic)
def read_studies(session: SessionDep, p: CurrentUser,
                 state: str | None = Query(None, max_length=200,
                                           description="comma list, e.g. queued,running"),
                 skip: int = Query(0, ge=0, le=10**9), limit: int = Query(100, ge=1, le=1000)):
    states = [s.strip() for s in state.split(",") if s.strip()] if state else None
    if states and (bad := [s for s in states if s not in STATES]):
        raise Invalid(("query", "state"), f"unknown state(s) {bad}; known: {','.join(STATES)}")
    rows, count = crud.list_studies(session, states, skip, limit)
    return {"data": [crud.study_public(s) for s in rows], "count": count}


@router.get("/templates/{design_id}")
def read_template(session: SessionDep, p: CurrentUser, design_id: IdPath):
    """What a study over a saved design's template samples: its uncertain plant parameters mapped
    onto the simulation (``params``), the number of vertices, and the law the design is for."""
    from backend.crud.errors import NotFound
    from backend.models import Design
    from rt_engine.core.study.template import n_vertices

    t = crud.design_template(session, design_id, None, ("path", "design_id"), missing=NotFound)
    return {**t, "n_vertices": n_vertices(t), "controller": crud.design_law(session.get(Design, design_id))}


@router.get("/{study_id}", response_model=StudyPublic)
def read(session: SessionDep, p: CurrentUser, study_id: IdPath):
    return crud.study_public(crud.get_study(session, study_id))


@router.post("/{study_id}/cancel", response_model=StudyPublic)
def cancel(request: Request, session: SessionDep, p: OperatorDep, study_id: IdPath):
    """Cancel a queued or running study (its runner stops at its next report; stored cases stay)."""
    s = crud.cancel_study(session, crud.get_study(session, study_id), p.actor, p.user_id)
    studies_live.publish(request.app, s)
    return crud.study_public(s)


def _statuses(status: str | None) -> list[str] | None:
    if not status:
        return None
    out = [s.strip() for s in status.split(",") if s.strip()]
    if bad := [s for s in out if s not in ("ok", "tripped", "failed")]:
        raise Invalid(("query", "status"), f"unknown status(es) {bad}; known: ok,tripped,failed")
    return out


@router.get("/{study_id}/cases", response_model=StudyCasesPublic)
def read_cases(session: SessionDep, p: CurrentUser, study_id: IdPath,
               skip: int = Query(0, ge=0, le=10**9), limit: int = Query(100, ge=1, le=1000),
               sort: SortKey = Query("index", description="case index or any index name"),
               order: Literal["asc", "desc"] = "asc",
               status: str | None = Query(None, max_length=50, description="comma list of ok,tripped,failed"),
               group: int | None = Query(None, ge=0, le=10**9, description="one group of grid values"),
               where: list[str] = Query([], max_length=20, description="e.g. J1>1 (repeatable; "
                                        "INDEX OP NUMBER, OP one of < <= > >= =, or INDEX=null)")):
    s = crud.get_study(session, study_id)
    rows, count = crud.query_cases(session, s, skip=skip, limit=limit, sort=sort, order=order,
                                   status=_statuses(status), group=group, where=crud.parse_where(where))
    return {"data": [crud.case_public(c) for c in rows], "count": count}


@router.get("/{study_id}/cases/{index}", response_model=StudyCaseDetail)
def read_case(session: SessionDep, p: CurrentUser, study_id: IdPath, index: int):
    """One stored case with its full resolved parameters."""
    s = crud.get_study(session, study_id)
    c = studies_runs.get_case_or_404(session, s, index)
    d = crud.case_public(c, params=True)
    d["runs"] = [{"run_id": r.run_id, "kind": r.kind} for r in studies_runs.case_runs(session, s.id, index)]
    return d


@router.post("/{study_id}/signals", response_model=StudySignalsAnswer)
def store_signals(session: SessionDep, p: OperatorDep, study_id: IdPath, body: StudySignalsIn):
    """Re-run chosen cases of a finished study (by index, or the worst N by an index) with full
    signals and store each as a completed run linked to its case; the re-simulated indices must
    equal the stored ones (409 otherwise, nothing stored). A case that has its run gets it back."""
    s = crud.get_study(session, study_id)
    return {"runs": studies_runs.store_signals(session, s, body, p.actor, p.user_id)}


@router.post("/{study_id}/cases/{index}/run", response_model=CaseRunAnswer, status_code=201)
def run_case(session: SessionDep, p: OperatorDep, study_id: IdPath, index: int,
             body: CaseRunIn | None = None):
    """Queue one case as an ordinary experiment (paced on the virtual rig by default; any rig and
    mode POST /experiments takes). A case with a perturbed plant needs ``nominal_plant: true``."""
    s = crud.get_study(session, study_id)
    exp, runs, dropped = studies_runs.queue_case(session, s, index, body or CaseRunIn(), p.actor, p.user_id)
    return {"experiment_id": exp.id, "run_ids": [r.id for r in runs], "dropped": dropped}


@router.get("/{study_id}/cases.csv", response_class=StreamingResponse,
            responses={200: {"content": {"text/csv": {}}}})
def cases_csv(session: SessionDep, p: CurrentUser, study_id: IdPath):
    """Every stored case, by index: index, group, sample, status, reason, varied parameters, indices."""
    from rt_engine.core.study import parse_study
    from rt_engine.core.study.table import table_header, table_row, varied_columns

    s = crud.get_study(session, study_id)
    spec = parse_study(s.spec)
    head = table_header(spec)
    varied = varied_columns(spec)
    q = (select(StudyCase).where(StudyCase.study_id == s.id).order_by(StudyCase.case_index)
         .execution_options(yield_per=1000))
    rows = session.scalars(q)

    def gen():
        buf = io.StringIO()
        w = csv.writer(buf)
        w.writerow(head)
        for i, c in enumerate(rows):
            w.writerow(table_row(spec, crud.case_public(c), varied))
            if i % 500 == 499:
                yield buf.getvalue()
                buf.seek(0)
                buf.truncate()
        yield buf.getvalue()

    return StreamingResponse(gen(), media_type="text/csv",
                             headers={"Content-Disposition":
                                      f'attachment; filename="study-{s.id}-cases.csv"'})


@router.get("/{study_id}/summary")
def read_summary(session: SessionDep, p: CurrentUser, study_id: IdPath,
                 threshold: list[str] = Query([], max_length=20, description="extra INDEX<X criteria, "
                                              "e.g. J3<3 (repeatable)")):
    """Per group of grid values: count, mean, std, min, p5/p50/p95, max of each index; fractions
    with J1 < 1, J2 < 1, tripped, failed, and below each threshold (the study's and these)."""
    extra = {}
    for i, t in enumerate(threshold):
        name, sep, value = t.partition("<")
        try:
            extra[name.strip()] = float(value)
        except ValueError:
            raise Invalid(("query", "threshold", i), f"{t!r}: expected INDEX<NUMBER, e.g. J3<3") from None
        if not sep or not math.isfinite(extra[name.strip()]):
            raise Invalid(("query", "threshold", i), f"{t!r}: expected INDEX<NUMBER, e.g. J3<3")
    return crud.summary(session, crud.get_study(session, study_id), extra)


def _live_load(app, token: str | None, study_id: int):
    from backend.models import Study

    with app.state.sessionmaker() as session:
        if code := viewer_code(session, token):
            return code, None
        s = session.get(Study, study_id)
        return (4404, None) if s is None else (0, studies_live.study_status(s))


@router.websocket("/{study_id}/live")
async def live(ws: WebSocket, study_id: IdPath):
    """``WS /api/v1/studies/{id}/live?token=...``: the study's status now, then at every report of
    its runner (results, heartbeat, finish) or a cancel; ``end`` once final, then the server
    closes. Messages as the run feeds' (contracts.md section 4): ``{"type": "status", "study_id",
    "state", "n_done", "n_cases", "progress", "cases_per_s", "eta_s", ...}``, ``{"type": "end"}``,
    ``{"type": "error", "code"}`` (4401 bad token, 4403 not allowed, 4404 unknown study)."""
    from backend.live import LiveKind, LiveMessage
    from backend.models.studies import STUDY_FINAL_STATES

    await ws.accept()
    app = ws.app
    hub = studies_live.study_hub(app)
    token = ws.query_params.get("token")
    q, _, _, _ = hub.subscribe(study_id, None)
    try:
        code, status = await run_in_threadpool(_live_load, app, token, study_id)   # after subscribing
        if code:
            msg = {4401: "invalid or missing token", 4403: "needs a viewer token",
                   4404: f"study {study_id} not found"}[code]
            await ws.send_text(LiveMessage.error(code, msg).text)
            await ws.close(code=code, reason=msg)
            return
        await ws.send_text(LiveMessage.status(status).text)
        if status["state"] in STUDY_FINAL_STATES:
            await ws.send_text(LiveMessage.end(status["state"]).text)
            await ws.close()
            return
        receiver = asyncio.ensure_future(until_disconnect(ws, q))
        try:
            while True:
                m = await q.get()
                if m is None:
                    return
                await ws.send_text(m.text)
                if m.kind is LiveKind.end:
                    await ws.close()
                    return
        finally:
            receiver.cancel()
    except (WebSocketDisconnect, RuntimeError):
        return
    finally:
        hub.unsubscribe(study_id, q)
