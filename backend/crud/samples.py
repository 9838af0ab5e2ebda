"""A run's sample rows: parse an engine's chunk, store it (idempotent by ``start``), store the
late rows of a run its engine lost, read the rows back in order or decimated.

Storage is ``run_signal_chunks``: ``n`` rows from row ``start``, little-endian float64,
row-major ``n x N_CHANNELS``. ``runs.stored_until`` counts the rows stored contiguously from
row 0, ``runs.n_stored`` all rows stored (gaps included).
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
from sqlalchemy import func, select, update
from sqlalchemy.dialects import postgresql, sqlite
from sqlalchemy.orm import Session

from backend.core.db import utcnow
from backend.crud.audit import audit
from backend.crud.engines import LOST_REASON
from backend.crud.errors import Conflict, Invalid
from backend.models import FailCause, Run, RunSignalChunk, RunState
from rt_engine.core.channels import N_CHANNELS

__all__ = ["ROW_BYTES", "parse_samples", "store_samples", "store_late_samples", "iter_chunks", "chunk_rows",
           "read_decimated", "chunks_after"]

ROW_BYTES = 8 * N_CHANNELS


def parse_samples(start_row: int, body: bytes) -> np.ndarray:
    """The rows of a samples body (Invalid if it is not whole rows of float64)."""
    if start_row < 0:
        raise Invalid(("query", "start"), "must be >= 0")
    if len(body) % ROW_BYTES:
        raise Invalid(("body",), f"{len(body)} bytes is not a whole number of rows of {N_CHANNELS} float64")
    return np.frombuffer(body, dtype="<f8").reshape(-1, N_CHANNELS)


def chunk_rows(chunk: RunSignalChunk) -> np.ndarray:
    """A stored chunk's rows (``chunk.n x N_CHANNELS``)."""
    return np.frombuffer(chunk.data, dtype="<f8").reshape(-1, N_CHANNELS)


def _insert_ignore(session: Session, values: dict) -> bool:
    dialect = session.get_bind().dialect.name
    mod = postgresql if dialect == "postgresql" else sqlite
    stmt = mod.insert(RunSignalChunk).values(**values).on_conflict_do_nothing()
    stmt = stmt.returning(RunSignalChunk.start)
    return session.execute(stmt).first() is not None   # (rowcount is -1 here with psycopg 3)


def store_samples(session: Session, run: Run, start_row: int, rows: np.ndarray) -> int:
    """Store a chunk (idempotent by start); returns the contiguous ``stored_until``. Commits.

    Rows before ``stored_until`` are already stored: a resent or overlapping chunk keeps only its
    new tail, so nothing is duplicated. A running run's ``last_heartbeat`` is refreshed.
    """
    skip = max(0, run.stored_until - start_row)
    new = rows[skip:]
    start_row += skip
    inserted = False
    if len(new):
        inserted = _insert_ignore(session, {"run_id": run.id, "start": start_row, "n": len(new),
                                            "data": new.tobytes()})
    now = utcnow()
    alive = run.state == RunState.running.value
    stored_until = run.stored_until
    if inserted:
        if start_row == run.stored_until and run.n_stored == run.stored_until:
            stored_until = start_row + len(new)          # the usual case: no gap anywhere
        else:
            cur = run.stored_until
            q = (select(RunSignalChunk.start, RunSignalChunk.n)
                 .where(RunSignalChunk.run_id == run.id, RunSignalChunk.start >= cur)
                 .order_by(RunSignalChunk.start))
            for s, n in session.execute(q):
                if s > cur:
                    break
                cur = max(cur, s + n)
            stored_until = cur
        values = {"n_stored": Run.n_stored + len(new), "stored_until": stored_until}
        if alive:
            values["last_heartbeat"] = now
        session.execute(update(Run).where(Run.id == run.id).values(**values))
    elif alive:
        session.execute(update(Run).where(Run.id == run.id).values(last_heartbeat=now))
    session.commit()
    return stored_until


def store_late_samples(session: Session, run: Run, start_row: int, rows: np.ndarray, actor: str,
                       resumed: bool = False) -> int:
    """Rows for a run that is already final: taken only when the heartbeat watchdog failed it
    (``fail_cause`` ``engine_lost``: its engine died or went silent; the rows come from the same
    engine's spill file, typically after a restart). Idempotent by ``start`` like any chunk; the
    state stays ``failed``; the reason, the run's telemetry (``recovered_samples``) and the audit
    log say how many rows came in afterwards. The caller has checked the run belongs to this
    engine. Returns the contiguous ``stored_until``.

    Raises
    ------
    Conflict
        The run is final for another reason (completed, aborted, cancelled, failed by its engine).
    """
    if run.state != RunState.failed.value or run.fail_cause != FailCause.engine_lost.value:
        raise Conflict(f"run {run.id} is {run.state} ({run.reason or 'no reason'}): late samples are taken "
                       f"only for a run failed by the heartbeat watchdog")
    n_before = run.n_stored
    stored_until = store_samples(session, run, start_row, rows)   # commits; the state is untouched
    session.refresh(run)
    gained = run.n_stored - n_before
    if gained <= 0:
        return stored_until
    tel = dict(run.telemetry or {})
    total = int(tel.get("recovered_samples") or 0) + gained
    after_restart = bool(resumed or tel.get("recovered_after_restart"))
    tel.update(recovered_samples=total, recovered_after_restart=after_restart)
    run.telemetry = tel
    run.reason = (f"{LOST_REASON}; {total} samples recovered afterwards"
                  + (" from the engine's spill file after its restart" if after_restart else ""))
    audit(session, actor, "run.samples_recovered", f"run:{run.id}",
          {"start": start_row, "n": gained, "stored_until": stored_until, "after_restart": bool(resumed)})
    session.commit()
    return stored_until


def iter_chunks(session: Session, run_id: int, from_row: int = 0,
                batch: int = 200) -> Iterator[RunSignalChunk]:
    """Signal chunks of a run in row order, ``batch`` rows of the table at a time."""
    last = from_row - 1
    first = True
    while True:
        q = select(RunSignalChunk).where(RunSignalChunk.run_id == run_id)
        if first and from_row > 0:
            # the chunk containing from_row, and the ones after
            head = session.scalar(select(func.max(RunSignalChunk.start)).where(
                RunSignalChunk.run_id == run_id, RunSignalChunk.start <= from_row))
            q = q.where(RunSignalChunk.start >= (head if head is not None else from_row))
        elif not first:
            q = q.where(RunSignalChunk.start > last)
        first = False
        rows = session.scalars(q.order_by(RunSignalChunk.start).limit(batch)).all()
        if not rows:
            return
        yield from rows
        last = rows[-1].start
        session.expunge_all()
        if len(rows) < batch:
            return


def chunks_after(session: Session, run_id: int, after: int, max_rows: int = 8192,
                 max_chunks: int = 200) -> list[RunSignalChunk]:
    """The run's chunks starting after row ``after``, in order, until about ``max_rows`` rows
    (at least one chunk; at most ``max_chunks``): one block of an export, in two short queries
    (which chunks by their sizes, then their data)."""
    heads = session.execute(select(RunSignalChunk.start, RunSignalChunk.n)
                            .where(RunSignalChunk.run_id == run_id, RunSignalChunk.start > after)
                            .order_by(RunSignalChunk.start).limit(max_chunks)).all()
    if not heads:
        return []
    n, last = 0, heads[-1][0]
    for start, rows in heads:
        n += rows
        if n >= max_rows:
            last = start
            break
    return list(session.scalars(select(RunSignalChunk)
                                .where(RunSignalChunk.run_id == run_id, RunSignalChunk.start > after,
                                       RunSignalChunk.start <= last)
                                .order_by(RunSignalChunk.start)))


def read_decimated(session: Session, run_id: int, first: int, stop: int | None, decimation: int,
                   columns: list[int] | None = None) -> np.ndarray:
    """Stored rows ``first``, ``first + decimation``, ... before ``stop`` (None: all), only the
    given column indices (None: all); ``k x len(columns)`` (rows in a gap are simply absent)."""
    out = []
    for ch in iter_chunks(session, run_id, from_row=first):
        if stop is not None and ch.start >= stop:
            break
        idx = np.arange(ch.start, ch.start + ch.n)
        m = (idx >= first) & ((idx - first) % decimation == 0)
        if stop is not None:
            m &= idx < stop
        if m.any():
            a = chunk_rows(ch)[m]
            out.append(a if columns is None else a[:, columns])
    width = N_CHANNELS if columns is None else len(columns)
    return np.concatenate(out) if out else np.zeros((0, width))
