"""The engine side (contracts.md §3): register, claim, heartbeat, start, samples, finish; and the
watchdog marking runs whose engine went silent as failed."""

from __future__ import annotations

from datetime import timedelta

import numpy as np
from sqlalchemy import select, update
from sqlalchemy.dialects import postgresql, sqlite
from sqlalchemy.orm import Session

from backend.core.db import utcnow
from backend.crud.audit import audit
from backend.crud.errors import Conflict, Forbidden, Invalid, NotFound
from backend.models import Engine, Record, Rig, Run, RunIndices, RunSignalChunk, RunState
from backend.models.runs import FINAL_STATES
from rt_engine.channels import CHANNEL_NAMES, N_CHANNELS

ROW_BYTES = 8 * N_CHANNELS
LOST_REASON = "engine heartbeat lost"


def register(session: Session, name: str, rigs: list[dict], token_id: int, actor: str) -> Engine:
    """Create the engine or, for a known name, take it over (new rigs, this token)."""
    eng = session.scalar(select(Engine).where(Engine.name == name))
    if eng is None:
        eng = Engine(name=name, token_id=token_id)
        session.add(eng)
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
    SQLite (one writer): an atomic compare-and-set ``UPDATE ... WHERE state='queued'``.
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
    q = (select(Run.id).where(Run.state == RunState.queued.value, Run.rig.in_(rigs))
         .order_by(Run.priority.desc(), Run.id).limit(1))
    pg = session.get_bind().dialect.name == "postgresql"
    for _ in range(20):
        run_id = session.scalar(q.with_for_update(skip_locked=True) if pg else q)
        if run_id is None:
            session.commit()
            return None
        now = utcnow()
        res = session.execute(update(Run).where(Run.id == run_id, Run.state == RunState.queued.value)
                              .values(state=RunState.running.value, engine_id=eng.id, claimed_at=now,
                                      last_heartbeat=now, claim_key=claim_key))
        if res.rowcount == 1:
            break
        session.rollback()
    else:
        return None
    audit(session, actor, "run.claim", f"run:{run_id}", {"engine_id": eng.id})
    session.commit()
    run = session.get(Run, run_id)
    session.refresh(run)
    return run, session.scalar(select(Record).where(Record.name == run.record))


def _abort_answer(run: Run) -> tuple[bool, str | None]:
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
        if run.state == RunState.running.value:
            run.last_heartbeat, run.progress, run.step = now, progress, step
    session.commit()
    if run is None:
        return False, None, None
    abort, reason = _abort_answer(run)
    return abort, reason, run


def start(session: Session, run: Run, snapshot: dict, n_steps: int, channels: list[str], actor: str) -> Run:
    if list(channels) != list(CHANNEL_NAMES):
        raise Invalid(("body", "channels"), f"channels must be exactly {list(CHANNEL_NAMES)}")
    if run.state != RunState.running.value:
        raise Conflict(f"run {run.id} is {run.state}, not running")
    now = utcnow()
    run.snapshot, run.n_steps, run.started_at, run.last_heartbeat = snapshot, n_steps, now, now
    audit(session, actor, "run.start", f"run:{run.id}", {"n_steps": n_steps})
    session.commit()
    return run


def _insert_ignore(session: Session, values: dict) -> bool:
    dialect = session.get_bind().dialect.name
    mod = postgresql if dialect == "postgresql" else sqlite
    stmt = mod.insert(RunSignalChunk).values(**values).on_conflict_do_nothing()
    stmt = stmt.returning(RunSignalChunk.start)
    return session.execute(stmt).first() is not None   # (rowcount is -1 here with psycopg 3)


def parse_samples(start_row: int, body: bytes) -> np.ndarray:
    """The rows of a samples body (Invalid if it is not whole rows of float64)."""
    if start_row < 0:
        raise Invalid(("query", "start"), "must be >= 0")
    if len(body) % ROW_BYTES:
        raise Invalid(("body",), f"{len(body)} bytes is not a whole number of rows of {N_CHANNELS} float64")
    return np.frombuffer(body, dtype="<f8").reshape(-1, N_CHANNELS)


def store_samples(session: Session, run: Run, start_row: int, rows: np.ndarray) -> int:
    """Store a chunk (idempotent by start); returns the contiguous ``stored_until``.

    Rows before ``stored_until`` are already stored: a resent or overlapping chunk keeps only its
    new tail, so nothing is duplicated.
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


def finish(session: Session, run: Run, body, actor: str) -> Run:
    if run.state in FINAL_STATES:
        raise Conflict(f"run {run.id} is already {run.state}")
    now = utcnow()
    reason = body.reason
    if body.state == "completed" and run.stored_until < body.n_samples:
        reason = (reason + "; " if reason else "") + (
            f"only {run.stored_until} of {body.n_samples} samples stored contiguously")
    res = session.execute(update(Run).where(Run.id == run.id, Run.state == RunState.running.value).values(
        state=body.state, reason=reason if body.state != "aborted" or reason else run.reason,
        trip_step=body.trip_step, telemetry=body.telemetry, finished_at=now,
        progress=1.0 if body.state == "completed" else run.progress,
        step=max(run.step or 0, body.n_samples - 1)))   # a fast run may end before its first heartbeat
    if res.rowcount != 1:
        session.rollback()
        raise Conflict(f"run {run.id} is not running")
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
    timeout; never re-queue (a hardware run must be looked at by a person)."""
    failed = []
    for rid, timeout in stale.items():
        cutoff = utcnow() - timedelta(seconds=timeout)
        res = session.execute(update(Run).where(Run.id == rid, Run.state == RunState.running.value,
                                                Run.last_heartbeat < cutoff)
                              .values(state=RunState.failed.value, reason=LOST_REASON, finished_at=utcnow()))
        if res.rowcount == 1:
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
