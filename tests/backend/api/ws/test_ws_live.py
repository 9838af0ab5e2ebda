"""The live WebSocket (contracts.md §4) with the TestClient."""

from __future__ import annotations

import pytest
from bt_utils import queue, rows, run_to_running, send, sqlite_db
from starlette.websockets import WebSocketDisconnect

from rt_engine.core.channels import CHANNEL_NAMES


@pytest.fixture
def db(tmp_path):
    """SQLite only here: this module tests the API, not the data layer (which runs on both)."""
    yield from sqlite_db(tmp_path)


def _token(h):
    return h["Authorization"].split()[1]


def _until(ws, kind):
    while True:
        m = ws.receive_json()
        if m["type"] == kind:
            return m


@pytest.fixture
def running(client, operator, engine_headers, engine_id):
    queue(client, operator)
    return run_to_running(client, engine_headers, engine_id, n_steps=2000)


def test_bad_token_closes_4401(client, running):
    with client.websocket_connect(f"/api/v1/runs/{running}/live?token=nope") as ws:
        m = ws.receive_json()
        assert m["type"] == "error" and m["code"] == 4401
        with pytest.raises(WebSocketDisconnect) as exc:
            ws.receive_json()
        assert exc.value.code == 4401


def test_engine_token_refused_and_unknown_run(client, viewer, engine_headers, running):
    with client.websocket_connect(f"/api/v1/runs/{running}/live?token={_token(engine_headers)}") as ws:
        assert ws.receive_json()["code"] == 4403
    with client.websocket_connect(f"/api/v1/runs/9999/live?token={_token(viewer)}") as ws:
        assert ws.receive_json()["code"] == 4404


def test_follow_a_run_live_decimated_then_end(client, viewer, engine_headers, engine_id, running):
    with client.websocket_connect(f"/api/v1/runs/{running}/live?token={_token(viewer)}") as ws:
        st = ws.receive_json()
        assert st["type"] == "status" and st["state"] == "running" and st["n_steps"] == 2000
        send(client, engine_headers, running, 0, 40)
        m = _until(ws, "samples")
        # dt = 5e-4 s, 200 rows/s -> every 10th row
        assert m["decimation"] == 10 and m["start"] == 0 and m["channels"] == list(CHANNEL_NAMES)
        assert m["data"] == rows(0, 40)[::10].tolist()
        send(client, engine_headers, running, 40, 45)   # rows 40..84 -> 40, 50, 60, 70, 80
        m = _until(ws, "samples")
        assert m["start"] == 40 and len(m["data"]) == 5
        client.post("/api/v1/engine/heartbeat", headers=engine_headers,
                    json={"engine_id": engine_id, "run_id": running, "progress": 0.5, "step": 1000})
        st = _until(ws, "status")
        assert st["progress"] == 0.5 and st["step"] == 1000
        client.post(f"/api/v1/engine/runs/{running}/finish", headers=engine_headers,
                    json={"state": "completed", "n_samples": 85})
        end = _until(ws, "end")
        assert end["state"] == "completed"
        with pytest.raises(WebSocketDisconnect):
            ws.receive_json()


def test_late_joiner_gets_recent_window_first(client, viewer, engine_headers, running):
    for k in range(0, 400, 40):
        send(client, engine_headers, running, k, 40)
    with client.websocket_connect(f"/api/v1/runs/{running}/live?token={_token(viewer)}") as ws:
        assert ws.receive_json()["type"] == "status"
        m = ws.receive_json()
        assert m["type"] == "samples" and m["start"] == 0 and len(m["data"]) == 40
        assert m["data"][-1] == rows(390, 1)[0].tolist()


def test_finished_run_sends_window_and_end(client, viewer, engine_headers, running):
    send(client, engine_headers, running, 0, 100)
    client.post(f"/api/v1/engine/runs/{running}/finish", headers=engine_headers,
                json={"state": "aborted", "reason": "e-stop", "n_samples": 100, "trip_step": 99})
    with client.websocket_connect(f"/api/v1/runs/{running}/live?token={_token(viewer)}") as ws:
        st = ws.receive_json()
        assert st["state"] == "aborted" and st["reason"] == "e-stop"
        m = ws.receive_json()
        assert m["type"] == "samples" and m["start"] == 0 and len(m["data"]) == 10
        assert ws.receive_json() == {"type": "end", "state": "aborted"}


def test_cancel_of_a_queued_run_ends_its_viewers(client, viewer, operator):
    rid = queue(client, operator)[0]
    with client.websocket_connect(f"/api/v1/runs/{rid}/live?token={_token(viewer)}") as ws:
        assert ws.receive_json()["state"] == "queued"
        client.post(f"/api/v1/runs/{rid}/cancel", headers=operator)
        assert _until(ws, "end")["state"] == "cancelled"


def test_viewer_leaving_unsubscribes(client, app, viewer, operator):
    import time

    rid = queue(client, operator)[0]
    with client.websocket_connect(f"/api/v1/runs/{rid}/live?token={_token(viewer)}") as ws:
        assert ws.receive_json()["state"] == "queued"
        assert app.state.hub.n_viewers(rid) == 1
    t0 = time.monotonic()
    while app.state.hub.n_viewers(rid):
        assert time.monotonic() - t0 < 10, "the viewer's subscription was not removed"
        time.sleep(0.02)
