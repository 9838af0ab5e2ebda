"""In-process hub of the engines' command channels (``WS /api/v1/engine/commands``).

An e-stop must reach the engine in one hop, not wait for the engine's next samples POST: the
routes that abort runs (``POST /queue/estop``, ``POST /runs/{id}/abort``) push an ``estop``
message here right after their transaction commits, and the engine's open WebSocket carries it
at once. Publishing is safe from any thread (routes run in the thread pool): delivery hops onto
each channel's event loop. An engine with no open channel (or connected to another backend
process) still learns the abort from the reply to its next samples/heartbeat POST.
"""

from __future__ import annotations

import asyncio
import json
import threading
import time

__all__ = ["CommandHub", "estop_message"]


def estop_message(run_id: int, reason: str | None, route_ns: int | None = None) -> str:
    """The e-stop for one run. ``route_ns`` (when the route that issued it began) and
    ``pushed_ns`` (now) are ``time.monotonic_ns()`` of this machine: the engine keeps them in the
    run's e-stop telemetry, so a benchmark can split call -> loop into its hops."""
    msg = {"type": "estop", "run_id": run_id, "reason": reason or "e-stop",
           "pushed_ns": time.monotonic_ns()}
    if route_ns is not None:
        msg["route_ns"] = route_ns
    return json.dumps(msg)


class CommandHub:
    """Open command channels keyed by engine id; each is ``(loop, asyncio.Queue)``."""

    def __init__(self):
        self._channels: dict[int, set] = {}
        self._lock = threading.Lock()
        self.pushed = 0

    def subscribe(self, engine_id: int) -> asyncio.Queue:
        """Register a channel (call from its event loop)."""
        q: asyncio.Queue = asyncio.Queue()
        with self._lock:
            self._channels.setdefault(engine_id, set()).add((asyncio.get_running_loop(), q))
        return q

    def unsubscribe(self, engine_id: int, q: asyncio.Queue) -> None:
        with self._lock:
            chans = self._channels.get(engine_id, set())
            chans.difference_update({c for c in chans if c[1] is q})
            if not chans:
                self._channels.pop(engine_id, None)

    def n_channels(self, engine_id: int) -> int:
        with self._lock:
            return len(self._channels.get(engine_id, ()))

    def push(self, engine_id: int | None, text: str) -> int:
        """Send ``text`` on every open channel of the engine (any thread); returns how many."""
        if engine_id is None:
            return 0
        with self._lock:
            chans = list(self._channels.get(engine_id, ()))
        try:
            here = asyncio.get_running_loop()
        except RuntimeError:
            here = None
        for loop, q in chans:
            if loop is here:   # a route on the channel's own loop: no thread hop
                q.put_nowait(text)
            else:
                try:
                    loop.call_soon_threadsafe(q.put_nowait, text)
                except RuntimeError:   # that loop is closed: the channel is going away
                    continue
            self.pushed += 1
        return len(chans)

    def push_estop(self, engine_id: int | None, run_id: int, reason: str | None,
                   route_ns: int | None = None) -> int:
        return self.push(engine_id, estop_message(run_id, reason, route_ns))
