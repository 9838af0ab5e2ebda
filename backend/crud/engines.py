"""The engine side (contracts.md §3): register, claim, heartbeat, start, finish (the samples are
`backend.crud.samples`); and the watchdog marking runs whose engine went silent as failed."""

from __future__ import annotations

from datetime import timedelta

from sqlalchemy import select
from sqlalchemy.orm import Session

from backend.core.db import utcnow
from backend.crud.audit import audit
from backend.crud.errors import Forbidden, Invalid, NotFound
from backend.crud.queue import claim_gate
from backend.crud.run_states import RunEvent, change_state, require_state
from backend.models import ApiToken, Engine, FailCause, Record, Rig, Run, RunIndices, RunState
from backend.models.runs import FINAL_STATES
from rt_engine.core.channels import CHANNEL_NAMES

LOST_REASON = "engine heartbeat lost"


def register(session: Session, name: str, rigs: list[dict], token_id: int, actor: str) -> Engine:
    """Create the engine, or re-register it (new rigs), under the token's one engine identity.

    An engine token is bound to one engine name: the one it was issued for (``engine_name``) or
    the first it registers. It may register only under that name. A name another token holds is
    refused (Forbidden), unless this token was issued for that name by an admin: then it replaces
    the other token, which is revoked (token rotation).
    """
    token = session.get(ApiToken, token_id)
    eng = session.scalar(select(Engine).where(Engine.name == name))
    refusal = None
    if token.engine_name is not None and token.engine_name != name:
        refusal = (f"this engine token is bound to engine {token.engine_name!r}; an engine named {name!r} "
                   f"needs a token of its own (POST /api/v1/engines/tokens)")
    elif (eng is not None and eng.token_id not in (None, token_id) and token.engine_name is None):
        refusal = (f"engine {name!r} is bound to another engine token; only that token, or one an admin "
                   f"issues for engine {name!r}, may register it")
    if refusal is not None:
        audit(session, actor, "engine.register.refused", f"token:{token_id}", {"name": name})
        session.commit()
        raise Forbidden(refusal)
    if eng is None:
        eng = Engine(name=name, token_id=token_id)
        session.add(eng)
    elif eng.token_id not in (None, token_id):   # rotation: the token issued for this engine wins
        old = session.get(ApiToken, eng.token_id)
        if old is not None:
            old.revoked = True
        audit(session, actor, "engine.token.replaced", f"engine:{eng.id}",
              {"old_token": eng.token_id, "new_token": token_id})
    token.engine_name = name
    eng.token_id = token_id
    eng.last_seen = utcnow()
    eng.rigs.clear()
    session.flush()
    for r in rigs:
        eng.rigs.append(Rig(name=r["name"], kind=r["kind"], hardware=r["hardware"], limits=r["limits"]))
    session.flush()
    audit(session, actor, "engine.register", f"engine:{eng.id}",
          {"name": name, "rigs": [r["name"] for r in rigs]})
    session.commit()
    return eng


def own_engine(session: Session, engine_id: int, token_id: int) -> Engine:
    eng = session.get(Engine, engine_id)
    if eng is None:
        raise NotFound(f"engine {engine_id} not found (register first)")
    if eng.token_id != token_id:
        raise Forbidden(f"engine {engine_id} is registered with another token")
    return eng


def own_run(session: Session, run_id: int, token_id: int) -> Run:
    run = session.get(Run, run_id)
    if run is None:
        raise NotFound(f"run {run_id} not found")
    eng = session.get(Engine, run.engine_id) if run.engine_id else None
    if eng is None or eng.token_id != token_id:
        raise Forbidden(f"run {run_id} was not claimed by an engine of this token")
    return run


def claim(session: Session, eng: Engine, actor: str,
          claim_key: str | None = None) -> tuple[Run, Record] | None:
    """Take the next queued run for one of the engine's rigs (priority desc, id asc), or None.

    Postgres: ``SELECT ... FOR UPDATE SKIP LOCKED`` so concurrent engines skip each other's rows.
    Either way the claim itself is `change_state`'s compare-and-set ``UPDATE ... WHERE state='queued'``
    (on SQLite, one writer, that alone decides).
    """
    rigs = [r.name for r in eng.rigs]
    eng.last_seen = utcnow()
    # A claim whose answer never reached the engine (a timed-out request, retried with the same
    # key) must not orphan the run: the run claimed under that key is handed out again.
    if claim_key:
        again = session.scalar(select(Run).where(Run.engine_id == eng.id, Run.claim_key == claim_key,
                                                 Run.state == RunState.running.value).limit(1))
        if again is not None:
            again.last_heartbeat = utcnow()
            session.commit()
            return again, session.scalar(select(Record).where(Record.name == again.record))
    gate = claim_gate(session)   # the lab queue: nothing while paused or held; the two-person rule
    if gate is None:
        session.commit()
        return None
    q = (select(Run.id).where(Run.state == RunState.queued.value, Run.rig.in_(rigs), gate)
         .order_by(Run.priority.desc(), Run.id).limit(1))
    pg = session.get_bind().dialect.name == "postgresql"
    for _ in range(20):
        run_id = session.scalar(q.with_for_update(skip_locked=True) if pg else q)
        if run_id is None:
            session.commit()
            return None
        now = utcnow()
        if change_state(session, run_id, RunEvent.claim, engine_id=eng.id, claimed_at=now, last_heartbeat=now,
                        claim_key=claim_key):
            break
        session.rollback()
    else:
        return None
    audit(session, actor, "run.claim", f"run:{run_id}", {"engine_id": eng.id})
    session.commit()
    run = session.get(Run, run_id)
    session.refresh(run)
    return run, session.scalar(select(Record).where(Record.name == run.record))


def abort_answer(run: Run) -> tuple[bool, str | None]:
    """What the engine is told in a heartbeat/samples answer: (abort?, reason)."""
    if run.state in FINAL_STATES:
        return True, run.reason or f"run is {run.state}"
    if run.abort_requested:
        return True, run.reason or "e-stop"
    return False, None


def heartbeat(session: Session, eng: Engine, run_id: int | None, progress: float, step: int,
              token_id: int) -> tuple[bool, str | None, Run | None]:
    now = utcnow()
    eng.last_seen = now
    run = None
    if run_id is not None:
        run = own_run(session, run_id, token_id)
        if run.engine_id != eng.id:
            raise Forbidden(f"run {run_id} was claimed by engine {run.engine_id}, not engine {eng.id}")
        if not change_state(session, run.id, RunEvent.heartbeat, last_heartbeat=now, progress=progress,
                            step=step):
            session.refresh(run)   # it ended meanwhile: the answer says so
    session.commit()
    if run is None:
        return False, None, None
    abort, reason = abort_answer(run)
    return abort, reason, run


def start(session: Session, run: Run, snapshot: dict, n_steps: int, channels: list[str], actor: str) -> Run:
    if list(channels) != list(CHANNEL_NAMES):
        raise Invalid(("body", "channels"), f"channels must be exactly {list(CHANNEL_NAMES)}")
    now = utcnow()
    require_state(session, run.id, RunEvent.start, snapshot=snapshot, n_steps=n_steps, started_at=now,
                  last_heartbeat=now)
    audit(session, actor, "run.start", f"run:{run.id}", {"n_steps": n_steps})
    session.commit()
    return run


def finish(session: Session, run: Run, body, actor: str) -> Run:
    """The engine's report of the end (completed, aborted or failed, with its ``fail_cause``)."""
    now = utcnow()
    reason = body.reason
    if body.state == "completed" and run.stored_until < body.n_samples:
        reason = (reason + "; " if reason else "") + (
            f"only {run.stored_until} of {body.n_samples} samples stored contiguously")
    failed = body.state == RunState.failed.value
    require_state(
        session, run.id, RunEvent.finish, body.state,
        reason=reason if body.state != "aborted" or reason else run.reason,
        fail_cause=(body.fail_cause or FailCause.engine_error.value) if failed else None,
        trip_step=body.trip_step, telemetry=body.telemetry, finished_at=now,
        progress=1.0 if body.state == "completed" else run.progress,
        step=max(run.step or 0, body.n_samples - 1))   # a fast run may end before its first heartbeat
    if body.indices:
        existing = session.get(RunIndices, run.id)
        if existing:
            existing.indices = body.indices
        else:
            session.add(RunIndices(run_id=run.id, indices=body.indices))
    audit(session, actor, "run.finish", f"run:{run.id}", {"state": body.state, "n_samples": body.n_samples})
    session.commit()
    session.refresh(run)
    return run


def mark_lost(session: Session, stale: dict[int, float]) -> list[int]:
    """Fail the given running runs (id -> timeout s) whose stored heartbeat is older than their
    timeout (``fail_cause`` ``engine_lost``); never re-queue (a hardware run must be looked at by
    a person)."""
    failed = []
    for rid, timeout in stale.items():
        cutoff = utcnow() - timedelta(seconds=timeout)
        if change_state(session, rid, RunEvent.lose, where=(Run.last_heartbeat < cutoff,), reason=LOST_REASON,
                        fail_cause=FailCause.engine_lost.value, finished_at=utcnow()):
            audit(session, "backend", "run.fail", f"run:{rid}", {"reason": LOST_REASON})
            failed.append(rid)
    session.commit()
    return failed


def running_runs(session: Session) -> dict[int, bool]:
    """Running run id -> whether the engine has reported ``start`` yet."""
    q = select(Run.id, Run.started_at).where(Run.state == RunState.running.value)
    return {rid: started is not None for rid, started in session.execute(q).all()}


def engine_state(eng: Engine, timeout: float) -> str:
    return "online" if eng.last_seen >= utcnow() - timedelta(seconds=timeout) else "offline"
