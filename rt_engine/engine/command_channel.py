"""The engine's end of the backend's command channel (``WS /api/v1/engine/commands``).

Why: an e-stop used to reach the engine only in the reply to its next samples POST, and that
POST waits behind the upload in flight, the backend's storage of it and the sender's 20 ms
period (44-150 ms measured, 86-298 steps at 2 kHz). On this channel the backend pushes the
e-stop the moment it is issued; the thread here sets the executor's e-stop word at once
(`EstopBoard` -> `RunExecutor.request_estop`), and the loop trips at the start of its next step.
The reply-borne abort stays as the fallback (a channel that is down, or a backend process that
does not hold it).

One daemon thread keeps the channel open and reconnects with exponential backoff and jitter
(``min_backoff_s`` doubling up to ``max_backoff_s``; reset once connected). A refused channel
(401/403 at the handshake, close codes 4403/4404) is retried at the slowest rate only.
"""

from __future__ import annotations

import json
import os
import random
import socket
import threading
import time
from collections import OrderedDict

__all__ = ["CommandChannel", "EstopBoard"]


class EstopBoard:
    """E-stops heard for runs, by run id, and the executor of the run being executed: an e-stop
    for that run reaches its executor at once, one for a run not attached yet (being prepared)
    is applied the moment its executor attaches."""

    def __init__(self, keep: int = 256):
        self._lock = threading.Lock()
        self._reasons: OrderedDict[int, str] = OrderedDict()
        self._keep = keep
        self._run_id: int | None = None
        self._executor = None

    def estop(self, run_id: int, reason: str, stamps: dict | None = None,
              source: str = "command channel") -> bool:
        """Record the e-stop; True if it went to a running executor now. ``stamps``: the
        backend's ``route_ns``/``pushed_ns`` from the message (kept in the run's telemetry)."""
        with self._lock:
            self._reasons[run_id] = reason
            while len(self._reasons) > self._keep:
                self._reasons.popitem(last=False)
            ex = self._executor if self._run_id == run_id else None
            if ex is not None:
                ex.request_estop(reason, source=source, backend_stamps=stamps)
        return ex is not None

    def pending(self, run_id: int) -> str | None:
        with self._lock:
            return self._reasons.get(run_id)

    def attach(self, run_id: int, executor) -> None:
        with self._lock:
            self._run_id, self._executor = run_id, executor
            reason = self._reasons.get(run_id)
            if reason is not None:
                executor.request_estop(reason, source="command channel")

    def detach(self) -> None:
        with self._lock:
            self._run_id = self._executor = None


class CommandChannel:
    """Keeps ``url`` open on a daemon thread and hands each e-stop to ``on_estop(run_id, reason)``.

    Parameters
    ----------
    url : str
        ``ws://HOST:PORT/api/v1/engine/commands?engine_id=N``.
    token : str
        The engine token (sent as ``Authorization: Bearer``).
    on_estop : callable
        Called on the channel's thread with ``(run_id, reason, stamps)``; must be quick
        (``stamps``: the backend's monotonic-ns ``route_ns``/``pushed_ns``, those it sent).
    log : callable, optional
        Progress lines ("command channel connected", disconnects).
    fifo_priority : int, optional
        Run the channel's thread under SCHED_FIFO at this priority, if permitted.
    """

    PING_S = 5.0     # our keepalive ping
    DEAD_S = 15.0    # nothing received for this long: the connection is dead, reconnect

    def __init__(self, url: str, token: str, on_estop, log=None, min_backoff_s: float = 0.1,
                 max_backoff_s: float = 5.0, open_timeout_s: float = 5.0, fifo_priority: int | None = None):
        self.url, self.on_estop = url, on_estop
        self._headers = {"Authorization": f"Bearer {token.strip()}"}
        self.log = log or (lambda line: None)
        self.min_backoff_s, self.max_backoff_s = float(min_backoff_s), float(max_backoff_s)
        self.open_timeout_s = float(open_timeout_s)
        self.fifo_priority = fifo_priority
        self.rt_applied: str | None = None
        self.connected = threading.Event()
        self._stop = threading.Event()
        self._sock: socket.socket | None = None
        self._was_up = False
        self._thread = threading.Thread(target=self._run, name="engine-commands", daemon=True)
        self.connects = 0
        self.estops = 0
        self.last_error: str | None = None

    def start(self) -> CommandChannel:
        self._thread.start()
        return self

    def stop(self, timeout: float = 5.0) -> None:
        self._stop.set()
        sock = self._sock
        if sock is not None:   # wake the blocked read
            try:
                sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
        self._thread.join(timeout)

    # -- the thread ---------------------------------------------------------------------------
    def _run(self) -> None:
        if self.fifo_priority is not None:
            # this thread sleeps in recv and works for microseconds per message: under SCHED_FIFO
            # (where permitted) it runs the moment an e-stop arrives, whatever else the machine runs
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(self.fifo_priority)))
                self.rt_applied = f"SCHED_FIFO {self.fifo_priority}"
            except (OSError, AttributeError, ValueError) as exc:
                self.rt_applied = f"SCHED_FIFO not set: {exc}"
        backoff = self.min_backoff_s
        while not self._stop.is_set():
            refused = False
            try:
                refused = self._session()
            except (OSError, ValueError) as exc:   # refused, reset, timed out, a bad frame
                self.last_error = f"{type(exc).__name__}: {exc}"
            except Exception as exc:  # noqa: BLE001 - the channel must outlive any one failure
                self.last_error = f"{type(exc).__name__}: {exc}"
                self.log(f"command channel: unexpected {self.last_error}")
            finally:
                self._sock = None
                if self.connected.is_set():
                    self.connected.clear()
                    if not self._stop.is_set():
                        self.log(f"command channel lost ({self.last_error}); reconnecting")
            if self._stop.is_set():
                return
            if self._was_up:   # it was connected: start the backoff again from the shortest
                backoff, self._was_up = self.min_backoff_s, False
            wait = self.max_backoff_s if refused else backoff
            if refused:
                self.log(f"command channel refused ({self.last_error}); retrying in {wait:g} s")
            self._stop.wait(wait * (0.5 + random.random() / 2))
            backoff = min(self.max_backoff_s, backoff * 2)

    def _session(self) -> bool:
        """One connection, from the handshake until it ends; True if the backend refused it.

        Sans-I/O (`websockets.client.ClientProtocol`) on a blocking socket read by this thread
        alone: a message is handled in the thread that read it, with no hand-over to another
        thread (each would wait to be scheduled and for the interpreter lock)."""
        from websockets.client import ClientProtocol
        from websockets.exceptions import InvalidStatus
        from websockets.frames import Opcode
        from websockets.http11 import Response
        from websockets.protocol import State
        from websockets.uri import parse_uri

        uri = parse_uri(self.url)
        proto = ClientProtocol(uri)
        request = proto.connect()
        for k, v in self._headers.items():
            request.headers[k] = v
        proto.send_request(request)
        sock = socket.create_connection((uri.host, uri.port), timeout=self.open_timeout_s)
        self._sock = sock
        try:
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            sock.sendall(b"".join(proto.data_to_send()))
            t_open = time.monotonic()
            parts: list[bytes] = []
            last_rx = last_ping = time.monotonic()
            while not self._stop.is_set():
                sock.settimeout(self.open_timeout_s if proto.state is State.CONNECTING else self.PING_S / 2)
                try:
                    data = sock.recv(65536)
                except TimeoutError:
                    data = None
                now = time.monotonic()
                if data is None:
                    if proto.state is State.CONNECTING and now - t_open > self.open_timeout_s:
                        raise TimeoutError("no handshake answer")
                    if now - last_rx > self.DEAD_S:
                        raise TimeoutError(f"nothing from the backend for {now - last_rx:.0f} s")
                elif data:
                    last_rx = now
                    proto.receive_data(data)
                else:
                    proto.receive_eof()
                for ev in proto.events_received():
                    if isinstance(ev, Response):
                        if isinstance(proto.handshake_exc, InvalidStatus):
                            status = proto.handshake_exc.response.status_code
                            self.last_error = f"handshake refused: HTTP {status}"
                            return status in (401, 403, 404)
                        if proto.handshake_exc is not None:
                            raise ValueError(f"handshake failed: {proto.handshake_exc}")
                    elif ev.opcode in (Opcode.TEXT, Opcode.CONT):
                        parts.append(ev.data)
                        if ev.fin:
                            text, parts = b"".join(parts).decode("utf-8", "replace"), []
                            if self._handle(text):
                                return True
                if proto.state is State.OPEN and now - last_ping > self.PING_S:
                    proto.send_ping(b"qftlab")
                    last_ping = now
                out = proto.data_to_send()   # pongs, our pings, the close handshake
                if out:
                    sock.sendall(b"".join(b for b in out if b))
                if proto.state is State.CLOSED or data == b"":
                    code = proto.close_code
                    self.last_error = f"closed by the backend (code {code})"
                    return code in (4403, 4404)
            return False
        finally:
            self._was_up = self._was_up or self.connected.is_set()
            sock.close()

    def _handle(self, text) -> bool:
        """One message; True if the backend refused this channel."""
        try:
            msg = json.loads(text)
        except (TypeError, ValueError):
            return False
        kind = msg.get("type") if isinstance(msg, dict) else None
        if kind == "estop" and isinstance(msg.get("run_id"), int):
            self.estops += 1
            stamps = {k: msg[k] for k in ("route_ns", "pushed_ns") if isinstance(msg.get(k), int)}
            self.on_estop(msg["run_id"], str(msg.get("reason") or "e-stop"), stamps)
        elif kind == "hello":
            self.connects += 1
            self.connected.set()
            rt = f"; {self.rt_applied}" if self.rt_applied else ""
            self.log(f"command channel connected (queue {(msg.get('queue') or {}).get('state')}{rt})")
        elif kind == "error":
            self.last_error = str(msg.get("detail"))
            return True
        return False

