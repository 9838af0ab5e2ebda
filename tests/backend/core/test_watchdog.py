"""The watchdog with an injected clock: both clocks must agree, unstarted runs get the start timeout."""

from __future__ import annotations

from datetime import timedelta

import pytest
from bt_utils import queue
from sqlalchemy import update

from backend.core.db import utcnow
from backend.models import Run
from backend.watchdog import Watchdog


@pytest.fixture(autouse=True)
def _app_watchdog_off(app):
    """These tests drive their own Watchdog with an injected clock. The app's background watchdog
    (real clock, 5 s) must not get there first: on a loaded box a test's steps take longer than
    that, and it failed the run before the test's own check (seen under load)."""
    wd = app.state.watchdog
    wd.timeout = wd.start_timeout = 1e9


class Clock:
    def __init__(self):
        self.t = 1000.0

    def __call__(self):
        return self.t


def _age_db_heartbeat(app, rid, seconds):
    with app.state.sessionmaker() as s:
        old = utcnow() - timedelta(seconds=seconds)
        s.execute(update(Run).where(Run.id == rid).values(last_heartbeat=old))
        s.commit()


def test_claimed_not_started_gets_start_timeout(client, app, operator, engine_headers, engine_id):
    rid = queue(client, operator)[0]
    client.post("/api/v1/engine/claim", headers=engine_headers, json={"engine_id": engine_id})
    clock = Clock()
    wd = Watchdog(app.state.sessionmaker, app.state.hub, timeout=5, start_timeout=30, clock=clock)
    _age_db_heartbeat(app, rid, 100)
    assert wd.check() == []
    assert _ticks(wd, clock, 10) == []  # > 5 s but < 30 s: still preparing
    assert _ticks(wd, clock, 25) == [rid]


def test_both_clocks_must_agree(client, app, operator, engine_headers, engine_id):
    from bt_utils import run_to_running

    queue(client, operator)
    rid = run_to_running(client, engine_headers, engine_id)
    clock = Clock()
    wd = Watchdog(app.state.sessionmaker, app.state.hub, timeout=5, start_timeout=30, clock=clock)
    assert wd.check() == []
    assert _ticks(wd, clock, 6) == []   # this process saw nothing for 6 s, but the DB heartbeat is
    _age_db_heartbeat(app, rid, 6)      # fresh (another backend got it)
    assert wd.check() == [rid]
    wd.touch(rid)


def _late_rows(client, engine_headers, rid, start, n):
    from bt_utils import rows

    return client.post(f"/api/v1/engine/runs/{rid}/samples?start={start}&resume=true",
                       headers={**engine_headers, "Content-Type": "application/octet-stream"},
                       content=rows(start, n).astype("<f8").tobytes())


def test_a_lost_run_has_fail_cause_engine_lost_and_takes_late_rows(client, app, operator, engine_headers,
                                                                   engine_id):
    """Late rows are accepted by the cause the watchdog recorded, not by the words of the reason:
    a run whose engine itself reported "engine heartbeat lost" as its failure takes none."""
    from bt_utils import run_to_running, send

    queue(client, operator)
    lost = run_to_running(client, engine_headers, engine_id)
    send(client, engine_headers, lost, 0, 10)
    clock = Clock()
    wd = Watchdog(app.state.sessionmaker, app.state.hub, timeout=5, start_timeout=30, clock=clock)
    wd.check()
    _age_db_heartbeat(app, lost, 6)
    assert _ticks(wd, clock, 6.0) == [lost]   # regular passes (one 6 s jump would be a stall: grace)
    run = client.get(f"/api/v1/runs/{lost}", headers=operator).json()
    assert run["state"] == "failed" and run["fail_cause"] == "engine_lost"
    assert run["reason"] == "engine heartbeat lost"
    r = _late_rows(client, engine_headers, lost, 10, 20)
    assert r.status_code == 200 and r.json()["stored_until"] == 30
    run = client.get(f"/api/v1/runs/{lost}", headers=operator).json()
    assert run["fail_cause"] == "engine_lost"
    assert run["reason"].startswith("engine heartbeat lost; 20 samples")
    assert _late_rows(client, engine_headers, lost, 30, 5).json()["stored_until"] == 35   # still, reworded

    queue(client, operator)
    own = run_to_running(client, engine_headers, engine_id)
    client.post(f"/api/v1/engine/runs/{own}/finish", headers=engine_headers,
                json={"state": "failed", "reason": "engine heartbeat lost", "n_samples": 0})
    assert client.get(f"/api/v1/runs/{own}", headers=operator).json()["fail_cause"] == "engine_error"
    r = _late_rows(client, engine_headers, own, 0, 5)
    assert r.status_code == 409 and "heartbeat watchdog" in r.json()["detail"]


def _ticks(wd, clock, seconds, step=0.5):
    """Regular watchdog passes every ``step`` s for ``seconds``; returns what they failed."""
    failed = []
    for _ in range(int(round(seconds / step))):
        clock.t += step
        failed += wd.check()
    return failed


def test_a_backend_stall_gives_every_running_run_a_full_timeout_of_grace(client, app, operator,
                                                                          engine_headers, engine_id):
    """Issue 11, finding 3: the backend paused (SIGSTOP) 8 s; the first pass afterwards sees every
    run silent for longer than the timeout on both clocks, yet the engines were fine: their
    heartbeats are waiting in the socket. Every run gets a full timeout from the end of the stall."""
    from bt_utils import run_to_running

    queue(client, operator)
    rid = run_to_running(client, engine_headers, engine_id)
    clock = Clock()
    wd = Watchdog(app.state.sessionmaker, app.state.hub, timeout=5, start_timeout=30, clock=clock)
    assert wd.interval == 0.5                       # passes every 0.5 s (WATCHDOG_INTERVAL)
    assert _ticks(wd, clock, 2.0) == []
    clock.t += 8.0                                  # no pass for 8 s: the process was stopped
    _age_db_heartbeat(app, rid, 10)
    assert wd.check() == []                         # the stall is noticed: grace, no verdict
    assert wd.stalls == 1 and wd.last_stall_s >= 7.5
    assert _ticks(wd, clock, 4.5) == []             # still within the timeout after the stall
    wd.touch(rid)                                   # the queued heartbeat is read
    assert _ticks(wd, clock, 4.5) == []
    # an engine that really went silent fails one timeout after its last heartbeat
    assert _ticks(wd, clock, 1.0) == [rid]


def test_a_stall_does_not_save_a_run_whose_engine_stays_silent(client, app, operator, engine_headers,
                                                                 engine_id):
    from bt_utils import run_to_running

    queue(client, operator)
    rid = run_to_running(client, engine_headers, engine_id)
    clock = Clock()
    wd = Watchdog(app.state.sessionmaker, app.state.hub, timeout=5, start_timeout=30, clock=clock)
    wd.check()
    clock.t += 30.0
    _age_db_heartbeat(app, rid, 40)
    assert wd.check() == []
    assert _ticks(wd, clock, 4.5) == []
    assert _ticks(wd, clock, 1.0) == [rid]         # the grace is one timeout, not forever


def test_late_passes_under_load_are_stalls_too(client, app, operator, engine_headers, engine_id):
    """A pass that runs late (the thread pool or the database kept it waiting) counts as a stall:
    the engines' requests were kept waiting just as long."""
    from bt_utils import run_to_running

    queue(client, operator)
    rid = run_to_running(client, engine_headers, engine_id)
    clock = Clock()
    wd = Watchdog(app.state.sessionmaker, app.state.hub, timeout=5, start_timeout=30, clock=clock)
    wd.check()
    _age_db_heartbeat(app, rid, 60)
    for _ in range(4):                              # passes 2 s apart: each one late by 1.5 s
        clock.t += 2.0
        assert wd.check() == []
    assert wd.stalls == 4
