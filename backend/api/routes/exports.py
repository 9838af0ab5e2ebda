"""Exports: a run's signals, a comparison's indices, a study's cases as .mat, .h5, .zip (CSV +
JSON metadata) or .csv (docs/exports.md).

The file is built in a bulk thread from short database sessions (the request's own session is
closed first, so no connection is held while it is written or downloaded), then streamed.
"""

from __future__ import annotations

from typing import Literal

from fastapi import APIRouter, Query, Request
from fastapi.responses import StreamingResponse

from backend.api.deps import CurrentUser, IdPath, SessionDep
from backend.api.routes.runs import _ids
from backend.exports.bulk import run_bulk
from backend.exports.formats import MEDIA_TYPES, write
from backend.exports.tables import compare_table, run_table, study_table

router = APIRouter(tags=["exports"])
Format = Literal["mat", "h5", "zip", "csv"]
FORMAT_DOC = ("mat: MATLAB (scipy.io); h5: HDF5; zip: CSV + JSON metadata; csv: the table alone")
READ_BLOCK = 1 << 20
FILES = {200: {"content": {t: {} for t in MEDIA_TYPES.values()},
               "description": "the file, named after what it holds (Content-Disposition)"}}


def attachment(stem: str, ext: str) -> dict:
    return {"Content-Disposition": f'attachment; filename="{stem}.{ext}"'}


def stream_file(f, media_type: str, headers: dict) -> StreamingResponse:
    """Stream an open temporary file, closing it at the end (or when the client goes away)."""
    def gen():
        try:
            while block := f.read(READ_BLOCK):
                yield block
        finally:
            f.close()

    return StreamingResponse(gen(), media_type=media_type, headers=headers)


async def _export(request: Request, session, build, arg, fmt: str) -> StreamingResponse:
    session.close()            # the principal is resolved: hold no connection from here on
    sm = request.app.state.sessionmaker

    def work():
        t = build(sm, arg)
        return write(t, fmt), t.stem

    f, stem = await run_bulk(request.app, work)
    return stream_file(f, MEDIA_TYPES[fmt], attachment(stem, fmt))


@router.get("/runs/export", response_class=StreamingResponse, responses=FILES)
async def export_comparison(request: Request, session: SessionDep, p: CurrentUser,
                            ids: str = Query(..., max_length=10000, description="comma list of run ids"),
                            format: Format = Query(..., description=FORMAT_DOC)):
    """A comparison's indices: one row per run (J1..J6, tracking, the paper's Table 2 beside),
    with each run's metadata (unknown ids: 404)."""
    return await _export(request, session, compare_table, _ids(ids), format)


@router.get("/runs/{run_id}/export", response_class=StreamingResponse, responses=FILES)
async def export_run(request: Request, session: SessionDep, p: CurrentUser, run_id: IdPath,
                     format: Format = Query(..., description=FORMAT_DOC)):
    """Every stored sample of every channel with its unit, and the run's record, scale,
    controller, law parameters, Ts, spec, snapshot, telemetry, indices and provenance."""
    return await _export(request, session, run_table, run_id, format)


@router.get("/studies/{study_id}/export", response_class=StreamingResponse, responses=FILES)
async def export_study(request: Request, session: SessionDep, p: CurrentUser, study_id: IdPath,
                       format: Format = Query(..., description=FORMAT_DOC)):
    """A study's stored cases (varied parameters, indices, status) and its spec."""
    return await _export(request, session, study_table, study_id, format)
