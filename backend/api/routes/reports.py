"""Reports: a run's, a comparison's and a study's, as a self-contained HTML page (figures as
inline SVG, nothing fetched: it opens offline) and as PDF; built in a bulk thread from short
database sessions (docs/exports.md)."""

from __future__ import annotations

from typing import Literal

from fastapi import APIRouter, Query, Request, Response

from backend.api.deps import CurrentUser, IdPath, SessionDep
from backend.api.routes.exports import attachment
from backend.api.routes.runs import _ids
from backend.exports.bulk import run_bulk
from backend.reports.render import compare_report, run_report, study_report, to_html, to_pdf

router = APIRouter(tags=["reports"])
Kind = Literal["html", "pdf"]
MEDIA = {"html": "text/html; charset=utf-8", "pdf": "application/pdf"}
DOCS = {200: {"content": {"text/html": {}, "application/pdf": {}}}}


async def _report(request: Request, session, build, arg, kind: str) -> Response:
    session.close()            # the principal is resolved: hold no connection while building
    sm = request.app.state.sessionmaker

    def work():
        r = build(sm, arg)
        return (to_html(r).encode() if kind == "html" else to_pdf(r)), r.stem

    body, stem = await run_bulk(request.app, work)
    # html opens in the browser (inline); pdf downloads, named after what it holds
    disp = attachment(f"{stem}-report", kind)
    if kind == "html":
        disp = {"Content-Disposition": disp["Content-Disposition"].replace("attachment", "inline")}
    return Response(body, media_type=MEDIA[kind], headers=disp)


@router.get("/runs/report.{kind}", response_class=Response, responses=DOCS)
async def comparison_report(request: Request, session: SessionDep, p: CurrentUser, kind: Kind,
                            ids: str = Query(..., max_length=10000, description="comma list of run ids")):
    """The Table-2 layout of the runs beside the paper's values, responses overlaid, provenance."""
    return await _report(request, session, compare_report, _ids(ids), kind)


@router.get("/runs/{run_id}/report.{kind}", response_class=Response, responses=DOCS)
async def run_report_route(request: Request, session: SessionDep, p: CurrentUser, run_id: IdPath, kind: Kind):
    """One run: facts, Table-2 layout beside the paper's values, floor responses, hysteresis,
    force and voltage, provenance."""
    return await _report(request, session, run_report, run_id, kind)


@router.get("/studies/{study_id}/report.{kind}", response_class=Response, responses=DOCS)
async def study_report_route(request: Request, session: SessionDep, p: CurrentUser, study_id: IdPath,
                             kind: Kind):
    """A study: the cases' counts, J1..J6 over the cases, the first cases, the spec."""
    return await _report(request, session, study_report, study_id, kind)
