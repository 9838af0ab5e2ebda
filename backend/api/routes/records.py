"""Ground-motion records: list built-ins and uploads; upload AT2/CSV."""

from __future__ import annotations

from typing import Annotated, Literal

import numpy as np
from fastapi import APIRouter, File, Form, Query, Request, UploadFile

from backend.api.deps import CurrentUser, IdPath, OperatorDep, SessionDep, SettingsDep
from backend.api.responses import json_response
from backend.crud.audit import audit
from backend.crud.errors import Invalid
from backend.crud.records import get_record, list_records, upload_record
from backend.schemas.lab import RecordPublic, RecordsPublic

router = APIRouter(prefix="/records", tags=["records"])


def _public(r) -> RecordPublic:
    return RecordPublic(id=r.id, name=r.name, source=r.source, filename=r.filename, dt=r.dt, npts=r.npts,
                        pga_g=r.pga_g, duration=(r.npts - 1) * r.dt, created_at=r.created_at)


@router.get("", response_model=RecordsPublic)
def read_records(session: SessionDep, p: CurrentUser,
                 source: Literal["builtin", "upload"] | None = Query(None)):
    rows, count = list_records(session, source)
    return RecordsPublic(data=[_public(r) for r in rows], count=count)


@router.get("/{record_id}", response_model=RecordPublic)
def read_record(session: SessionDep, p: CurrentUser, record_id: IdPath):
    return _public(get_record(session, record_id))


@router.get("/{record_id}/data")
def read_record_data(session: SessionDep, p: CurrentUser, record_id: IdPath):
    """The record as stored (unscaled, in g) for plotting: ``{"name", "dt", "accel_g": [...]}``
    (rendered in this worker thread a block at a time: a record can hold a million samples)."""
    r = get_record(session, record_id)
    return json_response({"name": r.name, "dt": r.dt, "accel_g": np.frombuffer(r.accel_g, dtype="<f8")})


def _decode_upload(raw: bytes) -> str:
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        try:
            text = raw.decode("latin-1")
        except UnicodeDecodeError:
            raise Invalid(("body", "file"), "not a text file") from None
    if "\x00" in text:
        raise Invalid(("body", "file"), "not a text file (NUL bytes)")
    return text


@router.post("", response_model=RecordPublic, status_code=201)
async def create_record(request: Request, session: SessionDep, settings: SettingsDep, p: OperatorDep,
                        file: Annotated[UploadFile, File(description="AT2 or CSV file")],
                        name: Annotated[str | None, Form(max_length=100)] = None,
                        format: Annotated[Literal["at2", "csv"] | None, Form()] = None):
    """Upload a record; a parse error is a 422 naming the line. Parsed in a bulk thread
    (a million-line file takes seconds: the event loop keeps serving meanwhile)."""
    session.close()   # no connection held while the file arrives; the worker thread takes one
    raw = await file.read(settings.MAX_UPLOAD_BYTES + 1)
    if len(raw) > settings.MAX_UPLOAD_BYTES:
        raise Invalid(("body", "file"), f"larger than {settings.MAX_UPLOAD_BYTES} bytes")

    def store() -> RecordPublic:
        row = upload_record(session, text=_decode_upload(raw), filename=file.filename or "", name=name,
                            fmt=format, uploaded_by=p.user_id)
        audit(session, p.actor, "record.upload", f"record:{row.id}", {"name": row.name, "npts": row.npts},
              p.user_id)
        session.commit()
        return _public(row)

    return await request.app.state.bulk.run(store)
