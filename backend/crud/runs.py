"""Runs as users see them: list, get, cancel, abort (e-stop), approve, reorder,
indices. (Their sample rows
are `backend.crud.samples`; what may happen to a run in which state is `backend.crud.run_states`.)"""

from __future__ import annotations

from sqlalchemy import String, cast, func, or_, select
from sqlalchemy.orm import Session

from backend.core.db import utcnow
from backend.crud.audit import audit
from backend.crud.errors import Forbidden, NotFound
from backend.crud.run_states import RunEvent, require_state
from backend.models import Experiment, Run, RunIndices, RunState


def get_run(session: Session, run_id: int) -> Run:
    run = session.get(Run, run_id)
    if run is None:
        raise NotFound(f"run {run_id} not found")
    return run


def list_runs(session: Session, *, states: list[str] | None = None, record: str | None = None,
              controller: str | None = None, rig: str | None = None, experiment_id: int | None = None,
              skip: int = 0, limit: int = 100, order: str = "newest", q: str | None = None,
              tags: list[str] | None = None, since=None, until=None):
    conds = _search_conds(q, tags, since, until)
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


def _like(text: str) -> str:
    return "%" + text.replace("\\", "\\\\").replace("%", "\\%").replace("_", "\\_") + "%"


def _search_conds(q: str | None, tags: list[str] | None, since, until) -> list:
    """Search: ``q`` in the experiment's name or notes or the run's notes (case-insensitive); every
    tag in ``tags`` on the run or on its experiment; created in [since, until]."""
    conds = []
    if q:
        pat = _like(q.lower())
        in_exp = select(Experiment.id).where(or_(func.lower(Experiment.name).like(pat, escape="\\"),
                                                 func.lower(Experiment.notes).like(pat, escape="\\")))
        conds.append(or_(Run.experiment_id.in_(in_exp), func.lower(Run.notes).like(pat, escape="\\")))
    for tag in tags or []:
        # tags are validated words (no quotes): the JSON text holds the quoted tag exactly once
        pat = _like(f'"{tag}"')
        exp_tagged = select(Experiment.id).where(cast(Experiment.tags, String).like(pat, escape="\\"))
        conds.append(or_(cast(Run.tags, String).like(pat, escape="\\"), Run.experiment_id.in_(exp_tagged)))
    if since is not None:
        conds.append(Run.created_at >= since)
    if until is not None:
        conds.append(Run.created_at <= until)
    return conds


def get_indices(session: Session, run_id: int) -> dict | None:
    row = session.get(RunIndices, run_id)
    return row.indices if row else None


def cancel_run(session: Session, run_id: int, actor: str, user_id: int | None) -> Run:
    """queued -> cancelled, atomically (a claim racing with it wins or loses cleanly); 409 otherwise."""
    run = get_run(session, run_id)
    require_state(session, run_id, RunEvent.cancel, finished_at=utcnow(), reason=f"cancelled by {actor}")
    audit(session, actor, "run.cancel", f"run:{run_id}", {}, user_id)
    session.commit()
    session.refresh(run)
    return run


def abort_run(session: Session, run_id: int, reason: str, actor: str, user_id: int | None) -> Run:
    """E-stop: flag a running run; the engine learns it in its next samples/heartbeat answer."""
    run = get_run(session, run_id)
    require_state(session, run_id, RunEvent.abort, abort_requested=True, reason=f"{reason} ({actor})",
                  hint=lambda s: " (use cancel for a queued run)" if s == RunState.queued.value else "")
    audit(session, actor, "run.abort", f"run:{run_id}", {"reason": reason}, user_id)
    session.commit()
    session.refresh(run)
    return run


def approve_run(session: Session, run_id: int, actor: str, user_id: int | None) -> Run:
    """The second operator's approval of a queued run (the two-person rule). The submitter cannot
    approve their own run (403); a run is approved once, and only while queued (409)."""
    run = get_run(session, run_id)
    if user_id is not None and run.created_by == user_id:
        raise Forbidden(f"run {run_id} was submitted by you: a second operator must approve it")
    require_state(session, run_id, RunEvent.approve, where=(Run.approved_by.is_(None),),
                  hint=lambda s: " (already approved)" if s == RunState.queued.value else "",
                  approved_by=user_id, approved_at=utcnow())
    audit(session, actor, "run.approve", f"run:{run_id}", {"submitted_by": run.created_by}, user_id)
    session.commit()
    session.refresh(run)
    return run


def reorder_run(session: Session, run_id: int, priority: int, actor: str, user_id: int | None) -> Run:
    run = get_run(session, run_id)
    require_state(session, run_id, RunEvent.reorder, priority=priority)
    audit(session, actor, "run.reorder", f"run:{run_id}", {"priority": priority}, user_id)
    session.commit()
    session.refresh(run)
    return run
