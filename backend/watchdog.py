"""Marks running runs ``failed`` ("engine heartbeat lost") when their engine goes silent.

A run is lost only when BOTH clocks agree: no heartbeat/samples seen by this process for the
timeout (``time.monotonic``), and the stored ``last_heartbeat`` is older than the timeout (so
several backends sharing one database don't fail each other's runs). After a backend restart
every running run gets a full timeout of grace. Hardware runs are never re-queued.
"""

from __future__ import annotations

import time

from backend.crud.engines import mark_lost, running_heartbeats


class Watchdog:
    def __init__(self, sessionmaker, hub, timeout: float, clock=time.monotonic):
        self.sessionmaker, self.hub, self.timeout, self.clock = sessionmaker, hub, timeout, clock
        self._seen: dict[int, float] = {}

    def touch(self, run_id: int) -> None:
        self._seen[run_id] = self.clock()

    def check(self) -> list[int]:
        """One pass; returns the ids of the runs it failed."""
        now = self.clock()
        with self.sessionmaker() as session:
            running = running_heartbeats(session)
            for rid in list(self._seen):
                if rid not in running:
                    del self._seen[rid]
            stale = []
            for rid in running:
                seen = self._seen.setdefault(rid, now)
                if now - seen > self.timeout:
                    stale.append(rid)
            failed = mark_lost(session, stale, self.timeout)
            for rid in failed:
                self._seen.pop(rid, None)
                from backend.models import Run

                run = session.get(Run, rid)
                self.hub.publish_end(rid, {"state": run.state, "progress": run.progress, "step": run.step,
                                           "n_steps": run.n_steps, "reason": run.reason, "run_id": rid})
        return failed
