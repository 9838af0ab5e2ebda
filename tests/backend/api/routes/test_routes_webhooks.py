"""Webhooks: CRUD (own only, 422s naming the field), and deliveries to a local HTTP receiver on
run finish / trip / e-stop: signed with HMAC-SHA256, retried with backoff, off the request path."""

from __future__ import annotations

import hashlib
import hmac
import json
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest
from bt_utils import queue, run_to_running, send
from support.procs import wait_for

API = "/api/v1"


class Receiver:
    """A local HTTP server recording each POST; answers ``fail`` 500s first, sleeps ``delay``."""

    def __init__(self, fail: int = 0, delay: float = 0.0):
        self.got: list[dict] = []
        self.fail, self.delay = fail, delay
        me = self

        class H(BaseHTTPRequestHandler):
            def do_POST(self):
                body = self.rfile.read(int(self.headers["Content-Length"]))
                if me.delay:
                    time.sleep(me.delay)
                me.got.append({"headers": dict(self.headers), "body": body})
                code = 500 if me.fail > 0 else 200
                me.fail -= 1
                self.send_response(code)
                self.send_header("Content-Length", "0")
                self.end_headers()

            def log_message(self, *a):
                pass

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), H)
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}/hook"
        threading.Thread(target=self.server.serve_forever, daemon=True).start()

    def events(self) -> list[str]:
        return [json.loads(g["body"])["event"] for g in self.got]

    def close(self):
        self.server.shutdown()
        self.server.server_close()


@pytest.fixture
def receiver():
    r = Receiver()
    yield r
    r.close()


@pytest.fixture
def fast(app):
    app.state.notifier.backoff = 0.05
    return app.state.notifier


def _hook(client, h, url, **kw) -> dict:
    r = client.post(f"{API}/webhooks", headers=h, json={"url": url, **kw})
    assert r.status_code == 201, r.text
    return r.json()


def _finish(client, eng, rid, **body):
    r = client.post(f"{API}/engine/runs/{rid}/finish", headers=eng,
                    json={"state": "completed", "n_samples": 10, "indices": {"J1": 0.7}, **body})
    assert r.status_code == 200, r.text


def _running(client, operator, eng, engine_id) -> int:
    queue(client, operator)
    rid = run_to_running(client, eng, engine_id, n_steps=10)
    send(client, eng, rid, 0, 10)
    return rid


def test_crud_own_only_and_secret_shown_once(client, operator, viewer):
    h = _hook(client, operator, "http://127.0.0.1:9/x", name="lab", events=["trip"])
    assert len(h["secret"]) >= 32 and h["events"] == ["trip"] and h["scope"] == "own"
    one = client.get(f"{API}/webhooks/{h['id']}", headers=operator).json()
    assert "secret" not in one and one["url"] == "http://127.0.0.1:9/x"
    assert client.get(f"{API}/webhooks", headers=operator).json()["count"] == 1
    assert client.get(f"{API}/webhooks", headers=viewer).json()["count"] == 0
    assert client.get(f"{API}/webhooks/{h['id']}", headers=viewer).status_code == 404
    assert client.delete(f"{API}/webhooks/{h['id']}", headers=viewer).status_code == 404
    r = client.patch(f"{API}/webhooks/{h['id']}", headers=operator, json={"events": ["finish", "estop"],
                                                                          "active": False})
    assert r.status_code == 200 and r.json()["events"] == ["estop", "finish"] and not r.json()["active"]
    assert client.delete(f"{API}/webhooks/{h['id']}", headers=operator).status_code == 204
    assert client.get(f"{API}/webhooks/{h['id']}", headers=operator).status_code == 404
    assert client.get(f"{API}/webhooks").status_code == 401


@pytest.mark.parametrize("body, field", [
    ({"url": "ftp://x/y"}, "url"), ({"url": "http://x", "events": ["boom"]}, "events"),
    ({"url": "http://x", "events": []}, "events"), ({"url": "http://x", "scope": "mine"}, "scope"),
    ({"url": "http://x", "secret": "short"}, "secret"), ({"url": "http://x", "colour": 1}, "colour"),
])
def test_bad_webhook_is_422_naming_the_field(client, operator, body, field):
    r = client.post(f"{API}/webhooks", headers=operator, json=body)
    assert r.status_code == 422, r.text
    assert field in r.json()["errors"][0]["loc"], r.json()


def test_finish_is_posted_signed(client, operator, engine_headers, engine_id, receiver, fast):
    hook = _hook(client, operator, receiver.url, secret="s" * 20)
    rid = _running(client, operator, engine_headers, engine_id)
    _finish(client, engine_headers, rid)
    wait_for(lambda: receiver.got, 20, "the finish notice")
    g = receiver.got[0]
    body = json.loads(g["body"])
    assert body["event"] == "run.finish" and body["run"]["id"] == rid and body["run"]["state"] == "completed"
    assert body["run"]["indices"]["J1"] == 0.7 and body["webhook_id"] == hook["id"]
    want = "sha256=" + hmac.new(b"s" * 20, g["body"], hashlib.sha256).hexdigest()
    assert g["headers"]["X-Qftlab-Signature"] == want
    assert g["headers"]["X-Qftlab-Event"] == "run.finish" and g["headers"]["X-Qftlab-Attempt"] == "1"
    wait_for(lambda: client.get(f"{API}/webhooks/{hook['id']}", headers=operator).json()["n_delivered"] == 1,
             10, "the delivery recorded")
    assert client.get(f"{API}/webhooks/{hook['id']}", headers=operator).json()["last_status"] == 200


def test_trip_and_estop(client, operator, engine_headers, engine_id, receiver, fast):
    _hook(client, operator, receiver.url)
    rid = _running(client, operator, engine_headers, engine_id)
    _finish(client, engine_headers, rid, state="aborted", trip_step=7, reason="stroke limit")
    wait_for(lambda: receiver.got, 20, "the trip notice")
    rid2 = _running(client, operator, engine_headers, engine_id)
    r = client.post(f"{API}/runs/{rid2}/abort", headers=operator, json={"reason": "e-stop"})
    assert r.status_code == 200
    wait_for(lambda: len(receiver.got) >= 2, 20, "the e-stop notice")
    time.sleep(0.3)
    assert receiver.events() == ["run.trip", "run.estop"]        # a trip once, not also as a finish
    trip = json.loads(receiver.got[0]["body"])["run"]
    assert trip["id"] == rid and trip["trip_step"] == 7 and trip["state"] == "aborted"
    assert json.loads(receiver.got[1]["body"])["run"]["id"] == rid2


def test_scope_own_and_all_and_events_filter(client, operator, make_user, engine_headers, engine_id, fast):
    mine, everyone, trips = Receiver(), Receiver(), Receiver()
    try:
        other = make_user("operator")
        _hook(client, operator, mine.url, events=["finish"])
        _hook(client, other, everyone.url, events=["finish"], scope="all")
        _hook(client, other, trips.url, events=["trip"], scope="all")
        rid = _running(client, operator, engine_headers, engine_id)
        _finish(client, engine_headers, rid)
        wait_for(lambda: mine.got and everyone.got, 20, "both notices")
        theirs = _running(client, other, engine_headers, engine_id)
        _finish(client, engine_headers, theirs)
        wait_for(lambda: len(everyone.got) == 2, 20, "the second notice")
        time.sleep(0.3)
        assert len(mine.got) == 1 and trips.got == []
    finally:
        for r in (mine, everyone, trips):
            r.close()


def test_retried_with_backoff_then_given_up(client, operator, engine_headers, engine_id, fast):
    flaky, dead = Receiver(fail=2), Receiver(fail=99)
    try:
        ok = _hook(client, operator, flaky.url)
        bad = _hook(client, operator, dead.url)
        rid = _running(client, operator, engine_headers, engine_id)
        _finish(client, engine_headers, rid)
        wait_for(lambda: len(flaky.got) == 3 and len(dead.got) == fast.attempts, 30, "the retries")
        assert [g["headers"]["X-Qftlab-Attempt"] for g in flaky.got] == ["1", "2", "3"]
        assert len({g["headers"]["X-Qftlab-Delivery"] for g in flaky.got}) == 1   # one delivery, retried
        h = lambda i: client.get(f"{API}/webhooks/{i}", headers=operator).json()  # noqa: E731
        wait_for(lambda: h(ok["id"])["n_delivered"] == 1 and h(bad["id"])["n_failed"] == 1, 10, "outcomes")
        assert "after 5 attempts" in h(bad["id"])["last_error"] and h(bad["id"])["last_status"] == 500
    finally:
        flaky.close()
        dead.close()


def test_a_slow_receiver_never_holds_the_finish_route(client, operator, engine_headers, engine_id, fast):
    slow = Receiver(delay=3.0)
    try:
        _hook(client, operator, slow.url)
        rid = _running(client, operator, engine_headers, engine_id)
        t0 = time.monotonic()
        _finish(client, engine_headers, rid)
        assert time.monotonic() - t0 < 2.5          # the POST to the receiver takes 3 s
        wait_for(lambda: slow.got, 30, "the slow notice")
    finally:
        slow.close()


def test_ping(client, operator, receiver, fast):
    hook = _hook(client, operator, receiver.url)
    assert client.post(f"{API}/webhooks/{hook['id']}/test", headers=operator).status_code == 202
    wait_for(lambda: receiver.got, 20, "the ping")
    assert receiver.events() == ["ping"]
