"""Marks running runs ``failed`` ("engine heartbeat lost") when their engine goes silent.

A run is lost only when BOTH clocks agree: no heartbeat/samples seen by this process for the
timeout (``time.monotonic``), and the stored ``last_heartbeat`` is older than the timeout (so
several backends sharing one database don't fail each other's runs). After a backend restart
every running run gets a full timeout of grace. A claimed run the engine has not started yet
(it is preparing: loading, the reference simulation) gets ``start_timeout`` instead. Hardware
runs are never re-queued.
"""

from __future__ import annotations

import time

from backend.crud.engines import mark_lost, running_runs


class Watchdog:
    def __init__(self, sessionmaker, hub, timeout: float, start_timeout: float | None = None,
                 clock=time.monotonic):
        self.sessionmaker, self.hub, self.timeout, self.clock = sessionmaker, hub, timeout, clock
        self.start_timeout = start_timeout
        self._seen: dict[int, float] = {}

    def touch(self, run_id: int) -> None:
        self._seen[run_id] = self.clock()

    def check(self) -> list[int]:
        """One pass; returns the ids of the runs it failed."""
        now = self.clock()
        with self.sessionmaker() as session:
            running = running_runs(session)
            for rid in list(self._seen):
                if rid not in running:
                    del self._seen[rid]
            stale = {}
            for rid, started in running.items():
                seen = self._seen.setdefault(rid, now)
                limit = self.timeout if started else max(self.timeout, self.start_timeout or self.timeout)
                if now - seen > limit:
                    stale[rid] = limit
            failed = mark_lost(session, stale)
            for rid in failed:
                self._seen.pop(rid, None)
                from backend.models import Run

                run = session.get(Run, rid)
                self.hub.publish_end(rid, {"state": run.state, "progress": run.progress, "step": run.step,
                                           "n_steps": run.n_steps, "reason": run.reason, "run_id": rid})
        return failed
