"""The in-process fan-out: decimation aligned on the row index, a bounded recent window; typed
messages whose wire text is serialised once, in the browsers' format."""

from __future__ import annotations

import asyncio
import json

import numpy as np

from backend.live import QUEUE_SIZE, LiveHub, LiveKind, LiveMessage, decimation_for, run_status
from rt_engine.core.channels import CHANNEL_NAMES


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
        msg = q.get_nowait()
        assert msg.kind is LiveKind.samples and msg.last_row == 30
        m = msg.payload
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
        for k in range(QUEUE_SIZE + 100):
            hub.publish_samples(1, k, np.zeros((1, 21)), 0.01)
        assert q.qsize() == QUEUE_SIZE and hub.dropped == 100

    asyncio.run(main())


def test_a_slow_viewer_drops_frames_but_gets_the_end():
    """Issue 11, finding 2: a viewer that reads nothing holds at most QUEUE_SIZE frames (~5 s), not
    every message of the run; the run's final status and end still reach it."""
    hub = LiveHub()

    async def main():
        slow, *_ = hub.subscribe(2, 5e-4)
        for k in range(0, 40 * 3000, 40):               # 60 s of a 2 kHz run in 40-row chunks
            hub.publish_samples(2, k, np.zeros((40, 21)), 5e-4)
        assert slow.qsize() == QUEUE_SIZE <= 256
        hub.publish_end(2, {"state": "completed"})
        texts = [slow.get_nowait().text for _ in range(slow.qsize())]
        assert [json.loads(t)["type"] for t in texts[-2:]] == ["status", "end"]
        assert all(json.loads(t)["type"] == "samples" for t in texts[:-2])

    asyncio.run(main())


def test_resent_rows_are_not_published_twice():
    hub = LiveHub(rate_hz=200)

    async def main():
        q, *_ = hub.subscribe(3, 0.01)                   # decimation 1
        hub.publish_samples(3, 0, np.zeros((40, 21)), 0.01)
        hub.publish_samples(3, 0, np.zeros((40, 21)), 0.01)      # the same chunk again
        hub.publish_samples(3, 20, np.ones((40, 21)), 0.01)      # overlapping: rows 40..59 are new
        msgs = [q.get_nowait().payload for _ in range(q.qsize())]
        assert [(m["start"], len(m["data"])) for m in msgs] == [(0, 40), (40, 20)]

    asyncio.run(main())


def test_messages_are_typed_and_keep_the_wire_format():
    """Viewers' queues carry (kind, payload) with the text made once; the text is exactly what
    browsers have always been sent (contracts.md section 4)."""
    hub = LiveHub(rate_hz=200)

    class FakeRun:
        id, state, progress, step, n_steps, reason = 4, "failed", 0.25, 50, 200, "engine heartbeat lost"

    async def main():
        q1, *_ = hub.subscribe(4, 0.01)
        q2, *_ = hub.subscribe(4, 0.01)
        hub.publish_samples(4, 0, np.full((2, 21), 0.5), 0.01)
        hub.publish_status(4, {"state": "running", "progress": 0.1, "step": 9, "n_steps": 200,
                               "reason": None, "run_id": 4})
        hub.publish_end(4, run_status(FakeRun))
        got1 = [q1.get_nowait() for _ in range(q1.qsize())]
        got2 = [q2.get_nowait() for _ in range(q2.qsize())]
        return got1, got2

    got1, got2 = asyncio.run(main())
    assert [m.kind for m in got1] == [LiveKind.samples, LiveKind.status, LiveKind.status, LiveKind.end]
    assert all(a is b for a, b in zip(got1, got2, strict=True))     # one object (one serialisation) each
    assert got1[0].text == ('{"type": "samples", "start": 0, "decimation": 1, "channels": '
                            + json.dumps(list(CHANNEL_NAMES)) + ', "data": '
                            + json.dumps([[0.5] * 21] * 2) + '}')
    assert got1[0].last_row == 1 and got1[1].last_row is None
    assert json.loads(got1[2].text) == {"type": "status", "state": "failed", "progress": 0.25, "step": 50,
                                        "n_steps": 200, "reason": "engine heartbeat lost", "run_id": 4}
    assert got1[3].text == '{"type": "end", "state": "failed"}'
    assert LiveMessage.error(4404, "run 9 not found").text == \
        '{"type": "error", "code": 4404, "detail": "run 9 not found"}'
