"""The run life cycle: one table of what may happen to a run in which state, and one way to do it.

Every change to a run that depends on its state (claim, start, heartbeat, cancel, abort,
reorder, approve, finish, the watchdog's "lost") goes through `change_state`: a single conditional
``UPDATE runs SET ... WHERE id = :id AND state IN (<the event's sources>) RETURNING id``. The
database decides, so of two writers racing for the same run (an engine finishing it while the
watchdog fails it, a claim against a cancel) exactly one takes; the other learns it did not and
gets `IllegalTransition` (409) from `require_state`.

::

    queued ──claim──▶ running ──finish──▶ completed | aborted | failed
      │  ▲ reorder     │  ▲ start, heartbeat, abort (e-stop flag)
      │  └─────────────┘  └──────────── (state unchanged)
      └──cancel──▶ cancelled           running ──lose (watchdog)──▶ failed (engine_lost)

``approve`` (the two-person rule) leaves a queued run queued, like ``reorder``.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from sqlalchemy import update
from sqlalchemy.orm import Session

from backend.crud.errors import Conflict
from backend.models import Run, RunState
from backend.models.runs import FINAL_STATES

__all__ = ["RunEvent", "Transition", "TRANSITIONS", "IllegalTransition", "change_state", "require_state",
           "can"]


class RunEvent(enum.StrEnum):
    claim = "claim"          # an engine takes the run
    start = "start"          # the engine has prepared it and starts the loop
    heartbeat = "heartbeat"  # progress (and proof of life) from the engine
    cancel = "cancel"        # a user withdraws a queued run
    abort = "abort"          # e-stop: flags the run; the engine stops it and reports `finish`
    reorder = "reorder"      # a user changes a queued run's priority
    approve = "approve"      # the two-person rule: a second operator approves a queued run
    finish = "finish"        # the engine reports the end
    lose = "lose"            # the heartbeat watchdog: the engine went silent


@dataclass(frozen=True)
class Transition:
    """``sources``: the states the event applies to; ``targets``: the states it may leave the run
    in (the source itself for an event that changes other columns only)."""

    sources: frozenset[RunState]
    targets: frozenset[RunState]
    refusal: str   # why it was refused, after "run N is <state>, "


def _t(sources, targets, refusal) -> Transition:
    return Transition(frozenset(sources), frozenset(targets), refusal)


_Q, _R = RunState.queued, RunState.running
TRANSITIONS: dict[RunEvent, Transition] = {
    RunEvent.claim: _t({_Q}, {_R}, "only a queued run can be claimed"),
    RunEvent.start: _t({_R}, {_R}, "not running"),
    RunEvent.heartbeat: _t({_R}, {_R}, "not running"),
    RunEvent.cancel: _t({_Q}, {RunState.cancelled}, "only a queued run can be cancelled"),
    RunEvent.abort: _t({_R}, {_R}, "only a running run can be aborted"),
    RunEvent.reorder: _t({_Q}, {_Q}, "only a queued run can be reordered"),
    RunEvent.approve: _t({_Q}, {_Q}, "only a queued run can be approved"),
    RunEvent.finish: _t({_R}, {RunState.completed, RunState.aborted, RunState.failed}, "not running"),
    RunEvent.lose: _t({_R}, {RunState.failed}, "not running"),
}


class IllegalTransition(Conflict):
    """The event does not apply to the run in its current state (HTTP 409)."""

    def __init__(self, run_id: int, event: RunEvent, state: str | None, detail: str | None = None):
        self.run_id, self.event, self.state = run_id, event, state
        super().__init__(detail or f"run {run_id} is {state}, {TRANSITIONS[event].refusal}")


def can(event: RunEvent, state: str, to: str | None = None) -> bool:
    """Whether ``event`` applies to a run in ``state`` (leading to ``to``, if given)."""
    t = TRANSITIONS[event]
    return state in t.sources and (to is None or to in t.targets)


def change_state(session: Session, run_id: int, event: RunEvent, to: str | None = None, *,
                 where=(), **values) -> bool:
    """Apply ``event`` to the run if, at the moment the database executes it, the run is still in
    one of the event's source states (and matches the extra ``where`` clauses); ``values`` are
    the other columns to set. Returns whether it took. Does not commit: on success the caller
    adds its audit entry and commits; on failure it rolls back (see `require_state`).

    Raises
    ------
    ValueError
        ``to`` is not a state this event can lead to (a programming error, not bad input).
    """
    t = TRANSITIONS[event]
    if to is None:
        if len(t.targets) != 1:
            raise ValueError(f"{event}: say which of {sorted(t.targets)} the run goes to")
        (to,) = t.targets
    if to not in t.targets:
        raise ValueError(f"{event} cannot lead to {to!r} (only {sorted(t.targets)})")
    if to not in t.sources:
        values["state"] = RunState(to).value
    stmt = (update(Run).where(Run.id == run_id, Run.state.in_([s.value for s in t.sources]), *where)
            .values(**values).returning(Run.id))
    # "fetch": the session's copy of the run takes the new values only if the database took them
    return session.execute(stmt, execution_options={"synchronize_session": "fetch"}).first() is not None


def require_state(session: Session, run_id: int, event: RunEvent, to: str | None = None, *,
                  where=(), hint=None, **values) -> None:
    """`change_state`, raising `IllegalTransition` (after a rollback) if it did not take.

    ``hint(state) -> str``, optional: extra words for the refusal (e.g. "use cancel").
    """
    if change_state(session, run_id, event, to, where=where, **values):
        return
    session.rollback()
    state = session.get(Run, run_id, populate_existing=True)
    current = state.state if state is not None else None
    detail = None
    if event in (RunEvent.finish,) and current in {s.value for s in FINAL_STATES}:
        detail = f"run {run_id} is already {current}"
    elif hint is not None:
        detail = f"run {run_id} is {current}, {TRANSITIONS[event].refusal}{hint(current)}"
    raise IllegalTransition(run_id, event, current, detail)
