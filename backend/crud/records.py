"""Ground-motion records: the built-ins (seeded from rt_engine) and uploads."""

from __future__ import annotations

import re

import numpy as np
from sqlalchemy import func, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from backend.crud.errors import Conflict, Invalid, NotFound
from backend.models import Record

NAME_RE = re.compile(r"^[A-Za-z0-9_.-]{1,100}$")


def _row_from_motion(gm, source: str, filename: str, uploaded_by: int | None) -> Record:
    a = np.ascontiguousarray(gm.accel_g, dtype="<f8")
    return Record(name=gm.name, source=source, filename=filename, dt=float(gm.dt), npts=int(a.size),
                  pga_g=float(np.max(np.abs(a))), accel_g=a.tobytes(), uploaded_by=uploaded_by)


def seed_builtin_records(session: Session) -> int:
    """Insert the built-in records missing from the table; returns how many were added."""
    from rt_engine.core.model.ground_motion import BUILTIN_RECORDS, load_record

    have = set(session.scalars(select(Record.name)))
    added = 0
    for name, meta in BUILTIN_RECORDS.items():
        if name in have:
            continue
        gm = load_record(name, scale=1.0)
        session.add(_row_from_motion(gm, "builtin", str(meta.get("file", "")), None))
        added += 1
    session.commit()
    return added


def list_records(session: Session, source: str | None = None):
    q = select(Record).order_by(Record.source, Record.name)
    if source:
        q = q.where(Record.source == source)
    rows = session.scalars(q).all()
    return rows, len(rows)


def get_record(session: Session, record_id: int) -> Record:
    row = session.get(Record, record_id)
    if row is None:
        raise NotFound(f"record {record_id} not found")
    return row


def record_by_name(session: Session, name: str) -> Record | None:
    return session.scalar(select(Record).where(Record.name == name))


def upload_record(session: Session, *, text: str, filename: str, name: str | None, fmt: str | None,
                  uploaded_by: int | None) -> Record:
    """Parse an AT2 or CSV upload (``RecordError`` -> 422 naming the line) and store it."""
    from rt_engine.core.model.ground_motion import BUILTIN_RECORDS, RecordError, parse_at2, parse_csv

    stem = re.sub(r"\.[A-Za-z0-9]+$", "", filename or "") or "upload"
    name = name or re.sub(r"[^A-Za-z0-9_.-]", "_", stem)[:100]
    if not NAME_RE.match(name):
        raise Invalid(("body", "name"), "record name must be 1..100 of letters, digits, '_', '.', '-'")
    if name in BUILTIN_RECORDS:
        raise Conflict(f"record name {name!r} is a built-in record")
    fmt = (fmt or ("at2" if filename.lower().endswith(".at2") else "csv")).lower()
    if fmt not in ("at2", "csv"):
        raise Invalid(("body", "format"), f"format must be 'at2' or 'csv', not {fmt!r}")
    parse = parse_at2 if fmt == "at2" else parse_csv
    try:
        gm = parse(text, name, scale=1.0, source=filename or name)
    except RecordError as exc:
        raise Invalid(("body", "file"), str(exc)) from None
    row = _row_from_motion(gm, "upload", filename, uploaded_by)
    session.add(row)
    try:
        session.flush()
    except IntegrityError:
        session.rollback()
        raise Conflict(f"a record named {name!r} exists") from None
    return row


def record_count(session: Session) -> int:
    return session.scalar(select(func.count()).select_from(Record))
