"""The engine's command channel against a stand-in WebSocket server: e-stops reach the executor
the moment they arrive (a realtime run trips within a step of hearing one, with no abort in
any HTTP reply), an e-stop for a run still being prepared is applied when it attaches, the
channel reconnects with backoff after a drop, and a refused channel is retried only slowly."""

from __future__ import annotations

import json
import queue
import socket
import threading
import time
from http import HTTPStatus

import pytest
from engine_helpers import backend_job, free_port
from websockets.exceptions import ConnectionClosed
from websockets.sync.server import serve

from rt_engine.engine.backend_client import BackendClient
from rt_engine.engine.command_channel import CommandChannel, EstopBoard
from rt_engine.engine.worker import Worker
from rt_engine.rigs.virtual import VirtualRig


class FakeCommands:
    """``WS /commands``: checks the bearer token, says hello, then sends what ``send`` is given."""

    def __init__(self, token: str = "tok"):
        self.token = token
        self.port = free_port(socket.SOCK_STREAM)
        self.outbox: queue.Queue = queue.Queue()
        self.handshakes = 0
        self.connections = 0
        self.refuse = False
        self._conns: list = []
        self.server = serve(self._handler, "127.0.0.1", self.port, process_request=self._check)
        threading.Thread(target=self.server.serve_forever, daemon=True).start()

    @property
    def url(self) -> str:
        return f"ws://127.0.0.1:{self.port}/api/v1/engine/commands?engine_id=7"

    def _check(self, connection, request):
        self.handshakes += 1
        if self.refuse or request.headers.get("Authorization") != f"Bearer {self.token}":
            return connection.respond(HTTPStatus.FORBIDDEN, "engine token refused\n")
        return None

    def _handler(self, ws):
        self.connections += 1
        self._conns.append(ws)
        ws.send(json.dumps({"type": "hello", "engine_id": 7, "queue": {"state": "armed"}}))
        while ws.close_code is None:
            try:
                text = self.outbox.get(timeout=0.05)
            except queue.Empty:
                continue
            try:
                ws.send(text)
            except ConnectionClosed:
                self.outbox.put(text)   # for the next connection
                return

    def estop(self, run_id: int, reason: str = "e-stop (user:test)", **stamps) -> None:
        self.outbox.put(json.dumps({"type": "estop", "run_id": run_id, "reason": reason, **stamps}))

    def drop(self) -> None:
        for ws in self._conns:
            ws.close()
        self._conns.clear()

    def close(self) -> None:
        self.server.shutdown()


@pytest.fixture
def fake_commands():
    fc = FakeCommands()
    yield fc
    fc.close()


def test_estops_are_handed_over_and_the_channel_reconnects(fake_commands):
    got = []
    ch = CommandChannel(fake_commands.url, "tok", lambda rid, why, stamps: got.append((rid, why, stamps)),
                        min_backoff_s=0.05, max_backoff_s=0.2).start()
    try:
        assert ch.connected.wait(10)
        fake_commands.estop(3, "smoke")
        t_end = time.monotonic() + 10
        while not got and time.monotonic() < t_end:
            time.sleep(0.005)
        assert got == [(3, "smoke", {})]
        fake_commands.drop()                       # the backend restarts, say
        t_end = time.monotonic() + 10
        while ch.connects < 2 and time.monotonic() < t_end:
            time.sleep(0.01)
        assert ch.connects == 2 and ch.connected.is_set()
        fake_commands.estop(4, pushed_ns=123, route_ns=100, other="x")
        t_end = time.monotonic() + 10
        while len(got) < 2 and time.monotonic() < t_end:
            time.sleep(0.005)
        assert got[-1] == (4, "e-stop (user:test)", {"pushed_ns": 123, "route_ns": 100})   # stamps only
    finally:
        ch.stop()
    assert not ch._thread.is_alive()


def test_a_refused_channel_is_retried_slowly(fake_commands):
    fake_commands.refuse = True
    ch = CommandChannel(fake_commands.url, "tok", lambda *a: None, min_backoff_s=0.01,
                        max_backoff_s=0.5).start()
    try:
        time.sleep(1.5)
        assert 1 <= fake_commands.handshakes <= 5, fake_commands.handshakes   # not ~150 at 10 ms
        assert not ch.connected.is_set() and "403" in ch.last_error
    finally:
        ch.stop()


class _Recorder:
    def __init__(self):
        self.calls = []

    def request_estop(self, reason, source=None, backend_stamps=None):
        self.calls.append((reason, source))


def test_the_board_applies_an_estop_heard_before_the_executor_attached():
    board = EstopBoard()
    ex = _Recorder()
    assert board.estop(5, "early") is False               # run 5 is still being prepared
    board.estop(6, "for another run")
    board.attach(5, ex)
    assert ex.calls == [("early", "command channel")]
    assert board.estop(5, "again") is True and len(ex.calls) == 2
    board.detach()
    assert board.estop(5, "after the run") is False and len(ex.calls) == 2
    other = _Recorder()
    board.attach(7, other)
    assert board.estop(6, "x") is False and other.calls == []


@pytest.mark.slow
def test_a_pushed_estop_stops_the_realtime_run_at_once(fake_backend, fake_commands, tmp_path):
    """The HTTP replies never say abort here: only the channel does, and the loop trips at the
    next step after the channel thread set the word. Bounds are generous (this box is shared
    and loaded; benchmarks/bench_estop.py measures the latency): 50 ms from the word to the
    loop, 500 ms from the push, 20 steps from the loop to the rig's safe_stop."""
    fb = fake_backend
    fb.jobs.append(backend_job(11, 20.0))
    client = BackendClient(fb.url, "tok")
    client.commands_url = lambda engine_id: fake_commands.url
    worker = Worker(client, {"virtual": VirtualRig()}, "t", tmp_path, poll_s=0.05, log=lambda line: None)
    th = threading.Thread(target=worker.serve, daemon=True)
    th.start()
    try:
        t_end = time.monotonic() + 120
        while fb.stored_until() < 2000 and time.monotonic() < t_end:
            time.sleep(0.01)
        assert fb.stored_until() >= 2000, "the run did not stream"
        t_push = time.monotonic_ns()
        fake_commands.estop(11, "e-stop (user:op)", pushed_ns=t_push)
        while 11 not in fb.finished and time.monotonic() < t_end:
            time.sleep(0.01)
    finally:
        worker.stop()
        th.join(30)
    fin = fb.finished[11]
    assert fin["state"] == "aborted" and "e-stop (user:op)" in fin["reason"]
    est = fin["telemetry"]["estop"]
    assert est["source"] == "command channel"
    assert 0 < est["request_to_seen_ms"] < 50, est                # word set -> the loop's next step
    assert 0 < est["seen_mono_ns"] - t_push < 500e6, est          # pushed -> loop saw it
    assert est["backend_pushed_mono_ns"] == t_push                # the backend's stamp, kept
    assert 0 < est["pushed_to_heard_ms"] < 500, est
    assert 0 <= est["seen_to_safe_steps"] < 20, est               # safe_stop right after (µs, unloaded)
    assert fb.abort_reason is None
    assert fin["n_samples"] == fin["trip_step"] + 1 == len(fb.rows())   # every sample kept
