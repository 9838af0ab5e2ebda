"""The lab queue's state (armed / paused / held) and the gate every claim passes.

- ``armed``: engines claim queued runs.
- ``paused``: a running run finishes; nothing new is claimed.
- ``held``: set by an e-stop, which in the same transaction flags every running run aborted
  (their engines are told before that, see `estop`); nothing is claimed until an operator
  re-arms with a reason.

The state is one row (``lab_queue``, id 1). A claim and an e-stop exclude each other on that row,
so no run is claimed once an e-stop holds it: on Postgres the claim holds it ``FOR SHARE`` and the
e-stop takes it ``FOR UPDATE``; on SQLite (one writer) each takes the write lock by writing the
row first. A run claimed in the moment before (after the engines were told) is found under the
lock and aborted like the others. Every change is audited in the change's own transaction.
"""

from __future__ import annotations

from collections.abc import Callable

from sqlalchemy import ColumnElement, false, or_, select, update
from sqlalchemy.orm import Session

from backend.core.db import utcnow
from backend.crud.audit import audit
from backend.crud.errors import Conflict
from backend.crud.run_states import RunEvent, change_state
from backend.models import QUEUE_ROW_ID, LabQueue, QueueState, RigSetting, Run, RunState

__all__ = ["get_queue", "claims_allowed", "claim_gate", "running_runs", "estop_reason", "estop", "pause",
           "arm"]


def _locked(session: Session, share: bool = False) -> LabQueue:
    """The queue row, locked for this transaction (see the module docstring)."""
    if session.get_bind().dialect.name == "postgresql":
        q = select(LabQueue).where(LabQueue.id == QUEUE_ROW_ID).with_for_update(read=share)
        row = session.scalar(q.execution_options(populate_existing=True))
    else:   # SQLite: a write takes the database's write lock until this transaction ends
        session.execute(update(LabQueue).where(LabQueue.id == QUEUE_ROW_ID).values(state=LabQueue.state))
        row = session.scalar(select(LabQueue).where(LabQueue.id == QUEUE_ROW_ID)
                             .execution_options(populate_existing=True))
    if row is None:   # migration 0005 makes the row; a database made some other way gets it here
        row = LabQueue(id=QUEUE_ROW_ID, state=QueueState.armed.value, since=utcnow(), by="backend",
                       reason="initial state")
        session.add(row)
        session.flush()
    return row


def get_queue(session: Session) -> LabQueue:
    row = session.get(LabQueue, QUEUE_ROW_ID, populate_existing=True)
    if row is None:
        row = _locked(session)
        session.commit()
    return row


def claims_allowed(session: Session) -> bool:
    """Whether the queue is armed, holding the queue row until the caller's transaction ends (a
    claim's: an e-stop then waits for it, and after the e-stop the claim sees ``held``). The
    study runner's claim asks this too: no study starts, or is resumed or taken over, while the
    queue is paused or held (a study already running computes on: it runs on the virtual rig
    only, never a rig an e-stop protects, and stops only if cancelled)."""
    return _locked(session, share=True).state == QueueState.armed.value


def claim_gate(session: Session) -> ColumnElement[bool] | None:
    """Called by a claim before it picks a run (inside the claim's transaction, holding the queue
    row until it commits). None while the queue is not armed: claim nothing. Otherwise the
    condition a run must meet to be claimed: the two-person rule (a hardware run on a rig with
    ``two_person`` set needs an approval)."""
    if not claims_allowed(session):
        return None
    two_person = select(RigSetting.rig_name).where(RigSetting.two_person.is_(True))
    return or_(Run.hardware.is_(False), Run.approved_by.is_not(None), Run.rig.not_in(two_person))


def _set(row: LabQueue, state: QueueState, actor: str, reason: str) -> str:
    before = row.state
    row.state, row.since, row.by, row.reason = state.value, utcnow(), actor, reason
    return before


def running_runs(session: Session) -> list[tuple[int, int | None]]:
    """(run id, engine id) of every running run: a plain read (no lock, nothing written)."""
    return [tuple(r) for r in session.execute(select(Run.id, Run.engine_id)
                                              .where(Run.state == RunState.running.value))]


def estop_reason(reason: str, actor: str) -> str:
    """The reason an e-stopped run gets (and its engine is told)."""
    return f"{reason} ({actor})"


def estop(session: Session, actor: str, user_id: int | None, reason: str = "e-stop",
          told: list[tuple[int, int | None]] | None = None,
          notify: Callable[[list[tuple[int, int | None, str]]], None] | None = None,
          ) -> tuple[LabQueue, list[Run]]:
    """Hold the queue and flag every running run aborted, in one transaction. Returns the queue
    and the runs flagged.

    The engines are to be told before this waits for the queue row's lock (on SQLite that wait
    is the database's write lock, which sleeps in steps of 1, 2, 5, 10 ms while sample inserts
    hold it): ``told`` are the (run, engine) pairs the caller already told, from
    `running_runs`. Holding the lock, the running runs are read again and ``notify([(run_id,
    engine_id, reason), ...])`` is called for any not told yet (claimed meanwhile: its engine
    ends it before the rig is touched, or within a step of its start).
    """
    why = estop_reason(reason, actor)
    row = _locked(session)
    running = running_runs(session)
    late = [(rid, eid) for rid, eid in running if (rid, eid) not in set(told or [])]
    if notify is not None and late:
        notify([(rid, eid, why) for rid, eid in late])
    before = _set(row, QueueState.held, actor, reason)
    # the run life cycle's own abort (running -> running, flagged); a run that ended meanwhile
    # (its engine finished it between the read and here) is left as it ended
    ids = [rid for rid, _ in running
           if change_state(session, rid, RunEvent.abort, abort_requested=True, reason=why)]
    for rid in ids:
        audit(session, actor, "run.abort", f"run:{rid}", {"reason": reason, "by": "queue e-stop"}, user_id)
    audit(session, actor, "queue.estop", "queue", {"reason": reason, "before": before, "aborted_runs": ids},
          user_id)
    session.commit()
    runs = list(session.scalars(select(Run).where(Run.id.in_(ids) if ids else false())
                                .execution_options(populate_existing=True)))
    return row, runs


def pause(session: Session, actor: str, user_id: int | None, reason: str = "paused") -> LabQueue:
    """armed -> paused (paused stays paused). A held queue is refused: only arming leaves it."""
    row = _locked(session)
    if row.state == QueueState.held.value:
        session.rollback()
        raise Conflict("the queue is held after an e-stop: arm it (with a reason) to leave that state")
    before = _set(row, QueueState.paused, actor, reason)
    audit(session, actor, "queue.pause", "queue", {"reason": reason, "before": before}, user_id)
    session.commit()
    return row


def arm(session: Session, actor: str, user_id: int | None, reason: str) -> LabQueue:
    """Any state -> armed: engines claim queued runs again."""
    row = _locked(session)
    before = _set(row, QueueState.armed, actor, reason)
    audit(session, actor, "queue.arm", "queue", {"reason": reason, "before": before}, user_id)
    session.commit()
    return row
