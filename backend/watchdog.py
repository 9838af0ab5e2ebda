"""Marks running runs ``failed`` (``fail_cause`` ``engine_lost``, reason "engine heartbeat lost")
when their engine goes silent.

A run is lost only when BOTH clocks agree: no heartbeat/samples seen by this process for the
timeout (``time.monotonic``), and the stored ``last_heartbeat`` is older than the timeout (so
several backends sharing one database don't fail each other's runs). After a backend restart
every running run gets a full timeout of grace. A claimed run the engine has not started yet
(it is preparing: loading, the reference simulation) gets ``start_timeout`` instead. Hardware
runs are never re-queued.

After a stall of this backend -- a pass that comes more than ``stall_s`` later than its
``interval`` (the process was stopped, e.g. SIGSTOP, or its event loop, thread pool or database
kept the pass waiting) -- every running run gets a full timeout of grace from the end of the
stall and that pass gives no verdict: the engines' heartbeats are waiting unread in the socket,
they were not silent.
"""

from __future__ import annotations

import time

from backend.crud.engines import mark_lost, running_runs
from backend.crud.runs import get_run
from backend.live import run_status


class Watchdog:
    def __init__(self, sessionmaker, hub, timeout: float, start_timeout: float | None = None,
                 clock=time.monotonic, interval: float = 0.5, stall_s: float = 1.0):
        self.sessionmaker, self.hub, self.timeout, self.clock = sessionmaker, hub, timeout, clock
        self.start_timeout = start_timeout
        self.interval, self.stall_s = interval, stall_s
        self._seen: dict[int, float] = {}
        self._last_pass: float | None = None
        self.stalls, self.last_stall_s = 0, 0.0
        self.last_ok: float | None = None   # clock() at the end of the last pass that reached the DB

    def _stalled(self, now: float) -> bool:
        """Whether this pass comes after a stall (counted in ``stalls``, ``last_stall_s``)."""
        last, self._last_pass = self._last_pass, now
        if last is None or now - last <= self.interval + self.stall_s:
            return False
        self.stalls += 1
        self.last_stall_s = now - last
        return True

    def touch(self, run_id: int) -> None:
        self._seen[run_id] = self.clock()

    def check(self) -> list[int]:
        """One pass; returns the ids of the runs it failed."""
        now = self.clock()
        stalled = self._stalled(now)
        with self.sessionmaker() as session:
            running = running_runs(session)
            for rid in list(self._seen):
                if rid not in running:
                    del self._seen[rid]
            if stalled:   # grace from now for every running run; no verdict on stale evidence
                for rid in running:
                    self._seen[rid] = max(self._seen.get(rid, now), now)
                self.last_ok = self.clock()
                return []
            stale = {}
            for rid, started in running.items():
                seen = self._seen.setdefault(rid, now)
                limit = self.timeout if started else max(self.timeout, self.start_timeout or self.timeout)
                if now - seen > limit:
                    stale[rid] = limit
            failed = mark_lost(session, stale)
            for rid in failed:
                self._seen.pop(rid, None)
                self.hub.publish_end(rid, run_status(get_run(session, rid)))
        self.last_ok = self.clock()
        return failed
