"""The watchdog with an injected clock: both clocks must agree, unstarted runs get the start timeout."""

from __future__ import annotations

from datetime import timedelta

from bt_utils import queue
from sqlalchemy import update

from backend.core.db import utcnow
from backend.models import Run
from backend.watchdog import Watchdog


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
    clock.t += 10                       # > 5 s but < 30 s: still preparing
    assert wd.check() == []
    clock.t += 25
    assert wd.check() == [rid]


def test_both_clocks_must_agree(client, app, operator, engine_headers, engine_id):
    from bt_utils import run_to_running

    queue(client, operator)
    rid = run_to_running(client, engine_headers, engine_id)
    clock = Clock()
    wd = Watchdog(app.state.sessionmaker, app.state.hub, timeout=5, start_timeout=30, clock=clock)
    assert wd.check() == []
    clock.t += 6                        # this process saw nothing for 6 s ...
    assert wd.check() == []             # ... but the DB heartbeat is fresh (another backend got it)
    _age_db_heartbeat(app, rid, 6)
    assert wd.check() == [rid]
    wd.touch(rid)
