"""The in-process fan-out: decimation aligned on the row index, a bounded recent window."""

from __future__ import annotations

import asyncio
import json

import numpy as np

from backend.live import LiveHub, decimation_for


def test_decimation_for():
    assert decimation_for(5e-4, 200) == 10
    assert decimation_for(1e-3, 200) == 5
    assert decimation_for(0.01, 200) == 1
    assert decimation_for(0, 200) == 1


def test_window_is_bounded_and_aligned():
    hub = LiveHub(rate_hz=200, window_s=1.0)

    async def main():
        q, d, window, had = hub.subscribe(7, 5e-4)
        assert d == 10 and window == [] and not had
        a = np.arange(30 * 21, dtype=float).reshape(30, 21)
        hub.publish_samples(7, 5, a, 5e-4)          # rows 5..34 -> 10, 20, 30
        m = json.loads(q.get_nowait())
        assert m["start"] == 10 and [r[0] for r in m["data"]] == [a[5, 0], a[15, 0], a[25, 0]]
        for k in range(35, 10000, 50):
            hub.publish_samples(7, k, np.zeros((50, 21)), 5e-4)
        _, _, window, had = hub.subscribe(7, 5e-4)
        assert had and len(window) == hub.window_rows(5e-4) == 201
        assert all(i % 10 == 0 for i, _ in window) and window[-1][0] == 10030
        hub.publish_end(7, {"state": "completed"})
        assert hub.n_viewers(7) == 0

    asyncio.run(main())


def test_full_queue_drops_instead_of_blocking():
    hub = LiveHub()

    async def main():
        q, *_ = hub.subscribe(1, 0.01)
        for k in range(2100):
            hub.publish_samples(1, k, np.zeros((1, 21)), 0.01)
        assert q.qsize() == 2000 and hub.dropped == 100

    asyncio.run(main())


def test_resent_rows_are_not_published_twice():
    hub = LiveHub(rate_hz=200)

    async def main():
        q, *_ = hub.subscribe(3, 0.01)                   # decimation 1
        hub.publish_samples(3, 0, np.zeros((40, 21)), 0.01)
        hub.publish_samples(3, 0, np.zeros((40, 21)), 0.01)      # the same chunk again
        hub.publish_samples(3, 20, np.ones((40, 21)), 0.01)      # overlapping: rows 40..59 are new
        msgs = [json.loads(q.get_nowait()) for _ in range(q.qsize())]
        assert [(m["start"], len(m["data"])) for m in msgs] == [(0, 40), (40, 20)]

    asyncio.run(main())
