"""What the e-stop needs to push before it reads the database: who may press it, what runs where.

Why: ``bench_estop.py`` split the e-stop's call -> loop time into its hops (command-channel
engine, quiet box): of ~10 ms p50, the route's three reads -- the token, its user, the running
runs -- took 3-8 ms p50/p90 and up to 23 ms (each an ORM query on a new session, waiting for the
interpreter lock while sample inserts run on the run path's threads). Both facts are known in
memory, so the route tells the engines first and reads the database after:

- :class:`OperatorTokens` -- bearer tokens that this process verified against the database
  within the last ``ttl_s`` and that carried the operator role and scope: token hash -> who.
  Any flush that changes a user or a token (revoke, role change, deactivation, password reset)
  empties it (:func:`watch_identity_writes`), so in this process a revoked token stops at once;
  another backend process's revocation is honoured here within ``ttl_s``. An e-stop that a
  just-revoked operator's token still gets through is the safe side of that window.
- :class:`RunningRuns` -- the run each engine is running, as its claim, samples and finish
  routes see it. A stale entry only costs an e-stop pushed for a run that ended (the engine
  ignores it); a missing one (a backend restarted mid-run) is caught by the route's database
  read, which pushes to every running run not told yet.
"""

from __future__ import annotations

import threading
import time

from sqlalchemy import event
from sqlalchemy.orm import sessionmaker

from backend.core.security import hash_token

__all__ = ["OperatorTokens", "RunningRuns", "watch_identity_writes"]


class OperatorTokens:
    """token sha256 -> (actor, user id, valid until monotonic s), for operator-or-above tokens."""

    def __init__(self, ttl_s: float = 30.0):
        self.ttl_s = float(ttl_s)
        self._lock = threading.Lock()
        self._by_hash: dict[str, tuple[str, int | None, float]] = {}

    def remember(self, token: str, actor: str, user_id: int | None, expires_in_s: float | None) -> None:
        """A token just verified in the database, whose principal may e-stop."""
        life = self.ttl_s if expires_in_s is None else min(self.ttl_s, expires_in_s)
        if life <= 0:
            return
        with self._lock:
            if len(self._by_hash) > 10_000:   # bounded: many sign-ins between two user writes
                self._by_hash.clear()
            self._by_hash[hash_token(token)] = (actor, user_id, time.monotonic() + life)

    def lookup(self, token: str | None) -> tuple[str, int | None] | None:
        """(actor, user id) if the token is known to be an operator's, else None (ask the DB)."""
        if not token:
            return None
        key = hash_token(token)
        with self._lock:
            hit = self._by_hash.get(key)
            if hit is None:
                return None
            if hit[2] <= time.monotonic():
                del self._by_hash[key]
                return None
            return hit[0], hit[1]

    def clear(self) -> None:
        with self._lock:
            self._by_hash.clear()

    def __len__(self) -> int:
        with self._lock:
            return len(self._by_hash)


def watch_identity_writes(sm: sessionmaker, tokens: OperatorTokens) -> None:
    """Empty ``tokens`` after any flush of ``sm``'s sessions that changed or deleted a User or an
    ApiToken (a new one -- a sign-in, a user created -- takes no trust from the others)."""
    from backend.models import ApiToken, User

    def after_flush(session, _ctx):
        for obj in (*session.dirty, *session.deleted):
            if isinstance(obj, (User, ApiToken)):
                tokens.clear()
                return

    event.listen(sm, "after_flush", after_flush)


class RunningRuns:
    """engine id -> the run it is running, from the engine API's own routes (any thread)."""

    def __init__(self):
        self._lock = threading.Lock()
        self._by_engine: dict[int, int] = {}

    def running(self, engine_id: int | None, run_id: int) -> None:
        if engine_id is None:
            return
        with self._lock:
            self._by_engine[engine_id] = run_id

    def ended(self, engine_id: int | None, run_id: int) -> None:
        with self._lock:
            if self._by_engine.get(engine_id) == run_id:
                del self._by_engine[engine_id]

    def pairs(self) -> list[tuple[int, int]]:
        """(run id, engine id) of every run known to be running (the order `running_runs` uses)."""
        with self._lock:
            return [(rid, eid) for eid, rid in self._by_engine.items()]
