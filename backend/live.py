"""In-process pub/sub: fan a run's samples and status out to its WebSocket viewers.

Each message is serialised once and the same text goes to every viewer. Publishing is safe from
any thread (route handlers run in a thread pool): delivery hops onto each viewer's event loop.
A viewer whose queue is full (a stalled browser) loses messages rather than slowing the engine.
"""

from __future__ import annotations

import asyncio
import json
import threading
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from rt_engine.channels import CHANNEL_NAMES

__all__ = ["LiveHub", "decimation_for"]

QUEUE_SIZE = 2000


def decimation_for(dt: float, rate_hz: float) -> int:
    """Keep every d-th row so a run at step ``dt`` shows about ``rate_hz`` rows per second."""
    if not dt or dt <= 0:
        return 1
    return max(1, int(round(1.0 / (dt * rate_hz))))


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
    def _fan_out(self, subscribers, text: str) -> None:
        try:
            here = asyncio.get_running_loop()
        except RuntimeError:
            here = None
        for loop, q in subscribers:
            if loop is here:
                self._put(q, text)
            else:
                try:
                    loop.call_soon_threadsafe(self._put, q, text)
                except RuntimeError:   # that loop is closed
                    pass

    def _put(self, q: asyncio.Queue, text: str) -> None:
        try:
            q.put_nowait(text)
        except asyncio.QueueFull:
            self.dropped += 1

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
            self._fan_out(subs, samples_message(idx0, d, data))

    def publish_status(self, run_id: int, status: dict) -> None:
        with self._lock:
            feed = self._feeds.get(run_id)
            subs = list(feed.subscribers) if feed else []
        if subs:
            self._fan_out(subs, json.dumps({"type": "status", **status}))

    def publish_end(self, run_id: int, status: dict) -> None:
        """The run is final: status, then end; the feed is dropped (late joiners read the DB)."""
        with self._lock:
            feed = self._feeds.pop(run_id, None)
            subs = list(feed.subscribers) if feed else []
        if subs:
            self._fan_out(subs, json.dumps({"type": "status", **status}))
            self._fan_out(subs, json.dumps({"type": "end", "state": status.get("state")}))


def samples_message(start: int, decimation: int, data: list, channels=CHANNEL_NAMES) -> str:
    return json.dumps({"type": "samples", "start": start, "decimation": decimation,
                       "channels": list(channels), "data": data})
