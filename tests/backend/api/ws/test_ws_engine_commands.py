"""The engine command channel ``WS /api/v1/engine/commands``: an e-stop (queue or one run) is
pushed to the engine that runs it the moment it is issued; a channel opened later still gets
the e-stops pending for its runs; only the engine's own token may open it."""

from __future__ import annotations

import json
import threading
import time

import pytest
from bt_utils import queue, run_to_running
from sqlalchemy import update
from starlette.websockets import WebSocketDisconnect

from backend.models import LabQueue


def _open(client, headers, engine_id):
    return client.websocket_connect(f"/api/v1/engine/commands?engine_id={engine_id}", headers=headers)


def _recv(ws) -> dict:
    return json.loads(ws.receive_text())


def test_queue_estop_is_pushed_to_the_running_runs_engine(client, operator, engine_headers, engine_id):
    queue(client, operator)
    rid = run_to_running(client, engine_headers, engine_id)
    with _open(client, engine_headers, engine_id) as ws:
        hello = _recv(ws)
        assert hello["type"] == "hello" and hello["engine_id"] == engine_id
        assert hello["queue"]["state"] == "armed"
        t0 = time.monotonic_ns()
        r = client.post("/api/v1/queue/estop", headers=operator, json={"reason": "smoke in the lab"})
        assert r.status_code == 200
        msg = _recv(ws)
        assert msg["type"] == "estop" and msg["run_id"] == rid and "smoke in the lab" in msg["reason"]
        # the route's stamps (this machine's monotonic clock), for bench_estop's breakdown
        assert t0 <= msg["route_ns"] <= msg["pushed_ns"] <= time.monotonic_ns(), msg


@pytest.mark.timeout(120)
def test_engines_are_told_before_the_estop_waits_for_the_lock(app, client, operator, engine_headers,
                                                              engine_id):
    """The e-stop tells the engines from a plain read, then waits for the queue row's lock (held
    here by another transaction, as a claim or, on SQLite, any sample insert holds it)."""
    queue(client, operator)
    rid = run_to_running(client, engine_headers, engine_id)
    answer = {}
    with _open(client, engine_headers, engine_id) as ws:
        _recv(ws)
        with app.state.engine.connect() as other:
            other.execute(update(LabQueue).values(reason=LabQueue.reason))   # holds the lock
            th = threading.Thread(target=lambda: answer.update(
                r=client.post("/api/v1/queue/estop", headers=operator)))
            th.start()
            msg = _recv(ws)
            assert msg["type"] == "estop" and msg["run_id"] == rid
            assert th.is_alive() and "r" not in answer      # still waiting for the lock
            other.rollback()
        th.join(60)
    assert answer["r"].status_code == 200 and answer["r"].json()["aborted_runs"] == [rid]
    assert client.get("/api/v1/queue", headers=operator).json()["state"] == "held"


def test_run_abort_is_pushed_too(client, operator, engine_headers, engine_id):
    queue(client, operator)
    rid = run_to_running(client, engine_headers, engine_id)
    with _open(client, engine_headers, engine_id) as ws:
        _recv(ws)
        assert client.post(f"/api/v1/runs/{rid}/abort", headers=operator).status_code == 200
        msg = _recv(ws)
        assert msg == {"type": "estop", "run_id": rid, "reason": msg["reason"], "pushed_ns": msg["pushed_ns"]}
        assert "e-stop" in msg["reason"]


def test_a_channel_opened_after_the_estop_gets_it_on_connect(client, operator, engine_headers, engine_id):
    queue(client, operator)
    rid = run_to_running(client, engine_headers, engine_id)
    client.post("/api/v1/queue/estop", headers=operator)
    with _open(client, engine_headers, engine_id) as ws:
        hello = _recv(ws)
        assert hello["queue"]["state"] == "held"
        assert _recv(ws)["run_id"] == rid


def test_only_the_engines_own_token_opens_its_channel(client, admin, operator, engine_headers, engine_id):
    with pytest.raises(WebSocketDisconnect):                   # no token
        with _open(client, {}, engine_id) as ws:
            ws.receive_text()
    with pytest.raises(WebSocketDisconnect):                   # a user token
        with _open(client, operator, engine_id) as ws:
            ws.receive_text()
    tok = client.post("/api/v1/engines/tokens", headers=admin, json={"name": "other"}).json()["token"]
    with _open(client, {"Authorization": f"Bearer {tok}"}, engine_id) as ws:   # another token's engine
        err = _recv(ws)
        assert err["type"] == "error" and err["code"] == 4403
    with _open(client, engine_headers, 999999) as ws:
        assert _recv(ws)["code"] == 4404
    r = client.get("/api/v1/engine/commands?engine_id=0", headers=engine_headers)
    assert r.status_code in (404, 405, 400, 422)
