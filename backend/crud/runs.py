"""Runs as users see them: list, get, cancel, abort (e-stop), reorder, indices, signal chunks; and
the late-sample ingest for a run its engine lost (rows recovered after the heartbeat watchdog
failed it)."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
from sqlalchemy import func, select, update
from sqlalchemy.orm import Session

from backend.core.db import utcnow
from backend.crud.audit import audit
from backend.crud.engines import LOST_REASON, store_samples
from backend.crud.errors import Conflict, NotFound
from backend.models import Run, RunIndices, RunSignalChunk, RunState


def get_run(session: Session, run_id: int) -> Run:
    run = session.get(Run, run_id)
    if run is None:
        raise NotFound(f"run {run_id} not found")
    return run


def list_runs(session: Session, *, states: list[str] | None = None, record: str | None = None,
              controller: str | None = None, rig: str | None = None, experiment_id: int | None = None,
              skip: int = 0, limit: int = 100, order: str = "newest"):
    conds = []
    if states:
        conds.append(Run.state.in_(states))
    if record:
        conds.append(Run.record == record)
    if controller:
        conds.append(Run.controller == controller)
    if rig:
        conds.append(Run.rig == rig)
    if experiment_id is not None:
        conds.append(Run.experiment_id == experiment_id)
    q = select(Run).where(*conds)
    q = q.order_by(Run.priority.desc(), Run.id) if order == "queue" else q.order_by(Run.id.desc())
    rows = session.scalars(q.offset(skip).limit(limit)).all()
    count = session.scalar(select(func.count(Run.id)).where(*conds))
    return rows, count


def get_indices(session: Session, run_id: int) -> dict | None:
    row = session.get(RunIndices, run_id)
    return row.indices if row else None


def cancel_run(session: Session, run_id: int, actor: str, user_id: int | None) -> Run:
    """queued -> cancelled, atomically (a claim racing with it wins or loses cleanly); 409 otherwise."""
    run = get_run(session, run_id)
    res = session.execute(update(Run).where(Run.id == run_id, Run.state == RunState.queued.value)
                          .values(state=RunState.cancelled.value, finished_at=utcnow(),
                                  reason=f"cancelled by {actor}"))
    if res.rowcount != 1:
        session.rollback()
        run = get_run(session, run_id)
        raise Conflict(f"run {run_id} is {run.state}, only a queued run can be cancelled")
    audit(session, actor, "run.cancel", f"run:{run_id}", {}, user_id)
    session.commit()
    session.refresh(run)
    return run


def abort_run(session: Session, run_id: int, reason: str, actor: str, user_id: int | None) -> Run:
    """E-stop: flag a running run; the engine learns it in its next samples/heartbeat answer."""
    run = get_run(session, run_id)
    res = session.execute(update(Run).where(Run.id == run_id, Run.state == RunState.running.value)
                          .values(abort_requested=True, reason=f"{reason} ({actor})"))
    if res.rowcount != 1:
        session.rollback()
        run = get_run(session, run_id)
        hint = " (use cancel for a queued run)" if run.state == RunState.queued.value else ""
        raise Conflict(f"run {run_id} is {run.state}, only a running run can be aborted{hint}")
    audit(session, actor, "run.abort", f"run:{run_id}", {"reason": reason}, user_id)
    session.commit()
    session.refresh(run)
    return run


def reorder_run(session: Session, run_id: int, priority: int, actor: str, user_id: int | None) -> Run:
    run = get_run(session, run_id)
    res = session.execute(update(Run).where(Run.id == run_id, Run.state == RunState.queued.value)
                          .values(priority=priority))
    if res.rowcount != 1:
        session.rollback()
        raise Conflict(f"run {run_id} is {run.state}, only a queued run can be reordered")
    audit(session, actor, "run.reorder", f"run:{run_id}", {"priority": priority}, user_id)
    session.commit()
    session.refresh(run)
    return run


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


def store_late_samples(session: Session, run: Run, start_row: int, rows: np.ndarray, actor: str,
                       resumed: bool = False) -> int:
    """Rows for a run that is already final: taken only when the heartbeat watchdog failed it
    (its engine died or went silent; the rows come from the same engine's spill file, typically
    after a restart). Idempotent by ``start`` like any chunk; the state stays ``failed``; the
    reason, the run's telemetry (``recovered_samples``) and the audit log say how many rows came
    in afterwards. The caller has checked the run belongs to this engine. Returns the
    contiguous ``stored_until``.

    Raises
    ------
    Conflict
        The run is final for another reason (completed, aborted, cancelled, failed by its engine).
    """
    if run.state != RunState.failed.value or not (run.reason or "").startswith(LOST_REASON):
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
