"""In-process pub/sub: fan a run's samples and status out to its WebSocket viewers.

Viewers' queues carry `LiveMessage`s: a kind (``samples``, ``status``, ``end``, ``error``), its
payload, and the wire text (contracts.md §4) serialised once when the message is made, so the
same text goes to every viewer and the forwarder never parses it back. Publishing is safe from
any thread (route handlers run in a thread pool): delivery hops onto each viewer's event loop,
once per loop for all its viewers. A viewer whose queue is full (a slow or stalled browser) loses
sample frames rather than slowing the engine or holding memory without bound; a status or end
message still gets in (the oldest queued message makes room).
"""

from __future__ import annotations

import asyncio
import enum
import json
import threading
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from rt_engine.core.channels import CHANNEL_NAMES

__all__ = ["LiveHub", "LiveKind", "LiveMessage", "decimation_for", "run_status"]

QUEUE_SIZE = 256   # ~5 s of frames at the engine's 50 chunks/s: a viewer further behind drops frames


def decimation_for(dt: float, rate_hz: float) -> int:
    """Keep every d-th row so a run at step ``dt`` shows about ``rate_hz`` rows per second."""
    if not dt or dt <= 0:
        return 1
    return max(1, int(round(1.0 / (dt * rate_hz))))


class LiveKind(enum.StrEnum):
    samples = "samples"   # decimated rows: start, decimation, channels, data
    status = "status"     # the run's state, progress, step, n_steps, reason, run_id
    end = "end"           # the run is final (state); the server closes after it
    error = "error"       # the connection is refused (code, detail)


@dataclass(frozen=True)
class LiveMessage:
    """One message to viewers: ``{"type": kind, **payload}`` on the wire (``text``)."""

    kind: LiveKind
    payload: dict
    text: str = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        object.__setattr__(self, "text", json.dumps({"type": self.kind.value, **self.payload}))

    @classmethod
    def samples(cls, start: int, decimation: int, data: list, channels=CHANNEL_NAMES) -> LiveMessage:
        return cls(LiveKind.samples, {"start": start, "decimation": decimation, "channels": list(channels),
                                      "data": data})

    @classmethod
    def status(cls, status: dict) -> LiveMessage:
        return cls(LiveKind.status, dict(status))

    @classmethod
    def end(cls, state: str | None) -> LiveMessage:
        return cls(LiveKind.end, {"state": state})

    @classmethod
    def error(cls, code: int, detail: str) -> LiveMessage:
        return cls(LiveKind.error, {"code": code, "detail": detail})

    @property
    def last_row(self) -> int | None:
        """The row index of a samples message's last row (None for other kinds or no rows)."""
        if self.kind is not LiveKind.samples or not self.payload["data"]:
            return None
        p = self.payload
        return p["start"] + (len(p["data"]) - 1) * p["decimation"]


def run_status(run) -> dict:
    """A run's ``status`` payload (the fields viewers follow)."""
    return {"state": run.state, "progress": run.progress, "step": run.step, "n_steps": run.n_steps,
            "reason": run.reason, "run_id": run.id}


@dataclass
class _RunFeed:
    decimation: int
    next_row: int = 0                                # rows before this were published already
    window: deque = field(default_factory=deque)     # (row index, list of floats), decimated
    subscribers: set = field(default_factory=set)    # (loop, queue)


class LiveHub:
    """Live feeds keyed by run id (see contracts.md §4 for the message shapes)."""

    def __init__(self, rate_hz: float = 200.0, window_s: float = 10.0):
        self.rate_hz, self.window_s = rate_hz, window_s
        self._feeds: dict[int, _RunFeed] = {}
        self._lock = threading.Lock()
        self.dropped = 0
        self.on_end = None    # called (run_id, status) when a run is final: the webhook notifier

    def _feed(self, run_id: int, dt: float | None) -> _RunFeed:
        feed = self._feeds.get(run_id)
        if feed is None:
            feed = self._feeds[run_id] = _RunFeed(decimation_for(dt or 0.0, self.rate_hz))
        return feed

    def window_rows(self, dt: float) -> int:
        return int(self.window_s * self.rate_hz) + 1

    # ---- viewers
    def subscribe(self, run_id: int, dt: float | None) -> tuple[asyncio.Queue, int, list, bool]:
        """Register a viewer (call from its event loop); returns (queue, decimation, window, had_feed)."""
        q: asyncio.Queue = asyncio.Queue(maxsize=QUEUE_SIZE)
        with self._lock:
            had = run_id in self._feeds and bool(self._feeds[run_id].window)
            feed = self._feed(run_id, dt)
            feed.subscribers.add((asyncio.get_running_loop(), q))
            window = list(feed.window)
        return q, feed.decimation, window, had

    def unsubscribe(self, run_id: int, q: asyncio.Queue) -> None:
        with self._lock:
            feed = self._feeds.get(run_id)
            if feed:
                feed.subscribers = {s for s in feed.subscribers if s[1] is not q}

    def n_viewers(self, run_id: int) -> int:
        feed = self._feeds.get(run_id)
        return len(feed.subscribers) if feed else 0

    # ---- publishers (any thread)
    def _fan_out(self, subscribers, msg: LiveMessage) -> None:
        try:
            here = asyncio.get_running_loop()
        except RuntimeError:
            here = None
        by_loop: dict = {}
        for loop, q in subscribers:
            by_loop.setdefault(loop, []).append(q)
        for loop, queues in by_loop.items():
            if loop is here:
                self._put_all(queues, msg)
            else:
                try:
                    loop.call_soon_threadsafe(self._put_all, queues, msg)
                except RuntimeError:   # that loop is closed
                    pass

    def _put_all(self, queues, msg: LiveMessage) -> None:
        for q in queues:
            self._put(q, msg)

    def _put(self, q: asyncio.Queue, msg: LiveMessage) -> None:
        try:
            q.put_nowait(msg)
        except asyncio.QueueFull:
            self.dropped += 1
            if msg.kind is LiveKind.samples:
                return                      # a frame lost: the viewer is behind
            q.get_nowait()                  # status/end must arrive: drop the oldest instead
            q.put_nowait(msg)

    def publish_samples(self, run_id: int, start: int, rows: np.ndarray, dt: float | None) -> None:
        """New full-rate rows from ``start``: keep the decimated ones for the window and viewers."""
        if len(rows) == 0:
            return
        with self._lock:
            feed = self._feed(run_id, dt)
            if start < feed.next_row:                # a resent chunk: publish only its new rows
                rows = rows[feed.next_row - start:]
                start = feed.next_row
                if len(rows) == 0:
                    return
            feed.next_row = start + len(rows)
            d = feed.decimation
            first = (-start) % d
            sel = rows[first::d]
            if len(sel) == 0:
                return
            data = sel.tolist()
            idx0 = start + first
            for i, r in enumerate(data):
                feed.window.append((idx0 + i * d, r))
            keep = self.window_rows(dt or 0)
            while len(feed.window) > keep:
                feed.window.popleft()
            subs = list(feed.subscribers)
        if subs:
            self._fan_out(subs, LiveMessage.samples(idx0, d, data))

    def publish_status(self, run_id: int, status: dict) -> None:
        with self._lock:
            feed = self._feeds.get(run_id)
            subs = list(feed.subscribers) if feed else []
        if subs:
            self._fan_out(subs, LiveMessage.status(status))

    def publish_end(self, run_id: int, status: dict) -> None:
        """The run is final: status, then end; the feed is dropped (late joiners read the DB)."""
        if self.on_end is not None:
            self.on_end(run_id, status)
        with self._lock:
            feed = self._feeds.pop(run_id, None)
            subs = list(feed.subscribers) if feed else []
        if subs:
            self._fan_out(subs, LiveMessage.status(status))
            self._fan_out(subs, LiveMessage.end(status.get("state")))
