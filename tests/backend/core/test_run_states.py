"""The run life cycle (backend.crud.run_states): the transition table, the one conditional UPDATE
that applies it (on SQLite and Postgres), and writers racing for the same run: exactly one wins."""

from __future__ import annotations

import threading

import pytest
from sqlalchemy import select

from backend.crud.errors import Conflict
from backend.crud.run_states import (
    TRANSITIONS,
    IllegalTransition,
    RunEvent,
    can,
    change_state,
    require_state,
)
from backend.models import Experiment, Run, RunState

S = RunState

# the life cycle as the product defines it (docs/backend.md): event -> {source: targets}
EXPECTED = {
    RunEvent.claim: {S.queued: {S.running}},
    RunEvent.cancel: {S.queued: {S.cancelled}},
    RunEvent.reorder: {S.queued: {S.queued}},
    RunEvent.approve: {S.queued: {S.queued}},   # the two-person rule
    RunEvent.start: {S.running: {S.running}},
    RunEvent.heartbeat: {S.running: {S.running}},
    RunEvent.abort: {S.running: {S.running}},
    RunEvent.finish: {S.running: {S.completed, S.aborted, S.failed}},
    RunEvent.lose: {S.running: {S.failed}},
}


def test_the_table_is_the_life_cycle():
    assert set(TRANSITIONS) == set(RunEvent) == set(EXPECTED)
    for event, legal in EXPECTED.items():
        for state in RunState:
            for to in RunState:
                assert can(event, state, to) == (to in legal.get(state, set())), (event, state, to)
    # nothing leaves a final state
    for state in (S.completed, S.failed, S.aborted, S.cancelled):
        assert not any(can(e, state) for e in RunEvent)


def _runs(app, states) -> list[int]:
    with app.state.sessionmaker() as s:
        exp = Experiment(name="life", request={})
        s.add(exp)
        s.flush()
        rows = [Run(experiment_id=exp.id, record="elcentro", controller="passive-on", rig="virtual",
                    mode="fast", spec={}, state=st.value) for st in states]
        s.add_all(rows)
        s.commit()
        return [r.id for r in rows]


def _state(app, rid) -> str:
    with app.state.sessionmaker() as s:
        return s.scalar(select(Run.state).where(Run.id == rid))


@pytest.mark.parametrize("event", list(RunEvent))
def test_change_state_takes_exactly_the_legal_transitions(app, event):
    targets = sorted(TRANSITIONS[event].targets)
    for to in targets:
        ids = _runs(app, list(RunState))
        with app.state.sessionmaker() as s:
            took = {st: change_state(s, rid, event, to if len(targets) > 1 else None, priority=7)
                    for st, rid in zip(RunState, ids, strict=True)}
            s.commit()
        for st, rid in zip(RunState, ids, strict=True):
            assert took[st] == can(event, st, to), (event, st, to)
            assert _state(app, rid) == (to if took[st] else st).value


def test_wrong_target_is_a_programming_error(app):
    (rid,) = _runs(app, [S.running])
    with app.state.sessionmaker() as s:
        with pytest.raises(ValueError, match="say which"):
            change_state(s, rid, RunEvent.finish)
        with pytest.raises(ValueError, match="cannot lead to 'queued'"):
            change_state(s, rid, RunEvent.finish, "queued")
    assert _state(app, rid) == "running"


def test_illegal_transition_is_a_409_naming_the_state(app):
    qid, fid = _runs(app, [S.queued, S.completed])
    with app.state.sessionmaker() as s:
        with pytest.raises(IllegalTransition) as exc:
            require_state(s, qid, RunEvent.finish, "completed")
        assert isinstance(exc.value, Conflict) and exc.value.status == 409
        assert str(exc.value) == f"run {qid} is queued, not running" and exc.value.state == "queued"
        with pytest.raises(IllegalTransition, match=f"run {fid} is already completed"):
            require_state(s, fid, RunEvent.finish, "failed")
        with pytest.raises(IllegalTransition, match=f"run {fid} is completed, only a queued run can be "
                                                    f"cancelled"):
            require_state(s, fid, RunEvent.cancel)


def test_extra_where_clauses_must_hold_too(app):
    """The watchdog's lose also needs a stale heartbeat: a fresh one keeps the run running."""
    (rid,) = _runs(app, [S.running])
    with app.state.sessionmaker() as s:
        assert not change_state(s, rid, RunEvent.lose, where=(Run.priority > 0,))
        assert change_state(s, rid, RunEvent.lose, where=(Run.priority == 0,))
        s.commit()
    assert _state(app, rid) == "failed"


RACES = [  # (what the first writer does, what the second does)
    ((RunEvent.finish, "completed"), (RunEvent.lose, None)),     # the engine's finish vs the watchdog
    ((RunEvent.finish, "completed"), (RunEvent.finish, "failed")),   # a finish retried on two connections
    ((RunEvent.claim, None), (RunEvent.cancel, None)),            # an engine's claim vs a user's cancel
]


@pytest.mark.parametrize("first, second", RACES, ids=lambda w: w[0].value)
def test_two_writers_racing_for_a_run_exactly_one_wins(app, first, second):
    source = next(iter(TRANSITIONS[first[0]].sources))
    ids = _runs(app, [source] * 15)
    writers = {"a": first, "b": second}
    won: dict[int, list[str]] = {rid: [] for rid in ids}
    errors = []
    barrier = threading.Barrier(2)

    def writer(name):
        event, to = writers[name]
        try:
            with app.state.sessionmaker() as s:
                for rid in ids:
                    barrier.wait(timeout=30)       # both hit the same run at the same moment
                    if change_state(s, rid, event, to, reason=f"by {name}"):
                        won[rid].append(name)
                    s.commit()
        except Exception as exc:  # noqa: BLE001 - reported below
            errors.append(exc)
            barrier.abort()

    threads = [threading.Thread(target=writer, args=(n,)) for n in writers]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=120)
    assert not errors, errors
    assert all(len(w) == 1 for w in won.values()), won
    with app.state.sessionmaker() as s:
        final = dict(s.execute(select(Run.id, Run.state)).all())
        reason = dict(s.execute(select(Run.id, Run.reason)).all())
    for rid, (name,) in won.items():
        event, to = writers[name]
        assert final[rid] == (to or next(iter(TRANSITIONS[event].targets)).value)
        assert reason[rid] == f"by {name}"          # the loser wrote nothing
