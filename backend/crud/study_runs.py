"""Studies, study-runner side: claim (or resume) a study, store case results idempotently,
heartbeat, finish.

A claim takes the oldest queued study, or a running one whose runner has been silent for
``stale_after_s`` (its runner died: the study resumes elsewhere), or a running one this same
runner name holds (the runner restarted). The answer lists the cases already stored; the
runner submits only the others. Results are inserted with ON CONFLICT DO NOTHING on
(study_id, case_index): a case stored twice (a retried post, a task rerun by Dask, two runners
after a takeover) is stored once, and the counters count only rows really inserted.
"""

from __future__ import annotations

from datetime import timedelta

from sqlalchemy import or_, select, update
from sqlalchemy.dialects import postgresql, sqlite
from sqlalchemy.orm import Session

from backend.core.db import utcnow
from backend.crud.audit import audit
from backend.crud.errors import Conflict, Forbidden
from backend.crud.queue import claims_allowed
from backend.crud.studies import STALE_AFTER_S, get_study
from backend.models import Study, StudyCase, StudyState
from backend.models.studies import INDEX_COLUMNS

__all__ = ["claim", "store_results", "heartbeat", "finish", "own_study", "done_indices"]


def own_study(session: Session, study_id: int, runner: str, token_id: int) -> Study:
    s = get_study(session, study_id)
    if s.runner_token_id != token_id:
        raise Forbidden(f"study {study_id} was not claimed with this token")
    return s


def _stop(s: Study, runner: str) -> tuple[bool, str | None]:
    if s.state != StudyState.running.value:
        return True, s.reason or f"study is {s.state}"
    if s.runner != runner:
        return True, f"study was taken over by runner {s.runner!r}"
    return False, None


def done_indices(session: Session, study_id: int) -> list[int]:
    return list(session.scalars(select(StudyCase.case_index).where(StudyCase.study_id == study_id)
                                .order_by(StudyCase.case_index)).all())


def claim(session: Session, runner: str, token_id: int, actor: str,
          stale_after_s: float = STALE_AFTER_S) -> Study | None:
    """The study this runner should run now (see the module docstring), or None; None while the
    lab queue is paused or held (`backend.crud.queue.claims_allowed`)."""
    if not claims_allowed(session):
        session.commit()
        return None
    now = utcnow()
    cutoff = now - timedelta(seconds=stale_after_s)
    running = Study.state == StudyState.running.value
    q = (select(Study.id).where(or_(Study.state == StudyState.queued.value,
                                    running & (Study.runner == runner),
                                    running & (Study.last_heartbeat < cutoff)))
         .order_by((Study.state == StudyState.queued.value), Study.id).limit(1))
    # own or stale running studies first (resume before starting new work), then the queue by id
    pg = session.get_bind().dialect.name == "postgresql"
    for _ in range(20):
        sid = session.scalar(q.with_for_update(skip_locked=True) if pg else q)
        if sid is None:
            session.commit()
            return None
        prev = session.get(Study, sid)
        was_state, was_claims = prev.state, prev.claims
        # compare-and-set on the claim counter: of two runners claiming at once, one wins
        res = session.execute(
            update(Study).where(Study.id == sid, Study.claims == was_claims)
            .values(state=StudyState.running.value, runner=runner, runner_token_id=token_id,
                    last_heartbeat=now, claims=was_claims + 1,
                    started_at=prev.started_at or now, reason=None, cases_per_s=None))
        if res.rowcount == 1:
            break
        session.rollback()
    else:
        return None
    audit(session, actor, "study.claim", f"study:{sid}",
          {"runner": runner, "resumed": was_state == "running"})
    session.commit()
    s = session.get(Study, sid)
    session.refresh(s)
    return s


def _row(study_id: int, r) -> dict:
    idx = r.indices or {}
    row = {"study_id": study_id, "case_index": r.index, "group_index": r.group, "sample_index": r.sample,
           "status": r.status, "reason": (r.reason or None) and r.reason[:500], "varied": r.varied,
           "params": r.params if r.params is None else {"record": r.record, "duration": r.duration,
                                                        **r.params},
           "violations": list(r.violations), "created_at": utcnow()}
    for k, col in INDEX_COLUMNS.items():
        v = idx.get(k)
        row[col] = None if v is None else float(v)
    return row


def store_results(session: Session, s: Study, runner: str, results: list, cases_per_s: float | None):
    """Insert new case results (a repeat is ignored); returns (stored, n_done, stop, reason).

    Results for a study no longer running for this runner are not stored (stop=True tells it).
    """
    stop, reason = _stop(s, runner)
    if stop:
        session.commit()
        return 0, s.n_done, stop, reason
    bad = [r.index for r in results if r.index >= s.n_cases]
    if bad:
        raise Conflict(f"case index {bad[0]} is beyond the study's {s.n_cases} cases")
    rows = [_row(s.id, r) for r in results]
    new_failed = new_tripped = new = 0
    if rows:
        mod = postgresql if session.get_bind().dialect.name == "postgresql" else sqlite
        stmt = (mod.insert(StudyCase).values(rows).on_conflict_do_nothing()
                .returning(StudyCase.case_index, StudyCase.status))
        inserted = session.execute(stmt).all()
        new = len(inserted)
        new_failed = sum(st == "failed" for _, st in inserted)
        new_tripped = sum(st == "tripped" for _, st in inserted)
    values = {"last_heartbeat": utcnow()}
    if cases_per_s is not None:
        values["cases_per_s"] = cases_per_s
    if new:
        values.update(n_done=Study.n_done + new, n_failed=Study.n_failed + new_failed,
                      n_tripped=Study.n_tripped + new_tripped)
    session.execute(update(Study).where(Study.id == s.id).values(**values))
    session.commit()
    session.refresh(s)
    return new, s.n_done, False, None


def heartbeat(session: Session, s: Study, runner: str, cases_per_s: float | None) -> tuple[bool, str | None]:
    stop, reason = _stop(s, runner)
    if not stop:
        s.last_heartbeat = utcnow()
        if cases_per_s is not None:
            s.cases_per_s = cases_per_s
    session.commit()
    return stop, reason


def finish(session: Session, s: Study, runner: str, state: str, reason: str | None, actor: str) -> Study:
    stop, why = _stop(s, runner)
    if stop:
        raise Conflict(f"study {s.id}: {why}")
    if state == StudyState.completed.value and s.n_done < s.n_cases:
        state, reason = StudyState.failed.value, (reason + "; " if reason else "") + (
            f"only {s.n_done} of {s.n_cases} cases stored")
    s.state, s.reason, s.finished_at = state, reason, utcnow()
    audit(session, actor, "study.finish", f"study:{s.id}", {"state": state, "n_done": s.n_done})
    session.commit()
    return s
