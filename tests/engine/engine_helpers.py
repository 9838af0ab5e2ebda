"""Engine test helpers: the rig emulator and `qftlab engine` as real subprocesses, and a tiny
stand-in for the backend's engine API (contract section 3) that can be taken down and up again."""

from __future__ import annotations

import json
import os
import socket
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import parse_qs, urlparse

import numpy as np
from support.procs import QFTLAB, ROOT, Proc, free_port

from rt_engine.core.channels import N_CHANNELS


def backend_job(run_id: int, duration: float, mode: str = "realtime") -> dict:
    """A claim answer (contract section 3) for El Centro on the virtual rig."""
    from rt_engine.core.model.ground_motion import load_record

    rec = load_record("elcentro")
    return {"run_id": run_id, "spec": {"record": "elcentro", "scale": 0.4, "duration": duration, "mode": mode,
                                       "rig": "virtual"},
            "record": {"name": rec.name, "dt": rec.dt, "accel_g": rec.accel_g.tolist()}}


def _env():
    env = dict(os.environ)
    env["PYTHONUNBUFFERED"] = "1"
    return env


def start_emulator(port: int, watchdog_ms: float = 10.0, rt_priority: int | None = None,
                   spin_us: float = 0.0) -> Proc:
    """`qftlab rig-emulator` as a subprocess (its counters go to ``err_lines``), returned once it
    printed its ready line."""
    extra = [] if rt_priority is None else ["--rt-priority", str(rt_priority)]
    if spin_us:
        extra += ["--spin-us", str(spin_us)]
    args = ["rig-emulator", "--port", str(port), "--watchdog-ms", str(watchdog_ms), *extra]
    proc = Proc(QFTLAB + args, env=_env(), stderr_apart=True)
    proc.wait_line(f"listening on 127.0.0.1:{port}", 60)
    return proc


def start_engine(args: list[str], cwd: Path | None = None) -> Proc:
    """`qftlab engine ARGS` as a subprocess (stderr apart, in ``err_lines``). For backend mode,
    follow with ``proc.wait_line("engine registered as", 60)``."""
    return Proc(QFTLAB + ["engine", *args], env=_env(), cwd=cwd or ROOT, stderr_apart=True)


class FakeBackend:
    """The engine API of contract section 3 in a thread: stores samples by ``start``
    (idempotent), answers abort when ``abort_reason`` is set. ``down()``/``up()`` close and reopen
    the listening socket on the same port (connection refused in between)."""

    def __init__(self, token: str = "tok"):
        self.token = token
        self.port = free_port(socket.SOCK_STREAM)
        self.jobs: list[dict] = []
        self.chunks: dict[int, np.ndarray] = {}
        self.calls: list[tuple[str, str]] = []
        self.started: dict[int, dict] = {}
        self.finished: dict[int, dict] = {}
        self.heartbeats = 0
        self.abort_reason: str | None = None
        self.lock = threading.Lock()
        self.server = None
        self.up()

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def stored_until(self) -> int:
        n = 0
        while n in self.chunks:
            n += len(self.chunks[n])
        return n

    def rows(self) -> np.ndarray:
        n, parts = 0, []
        while n in self.chunks:
            parts.append(self.chunks[n])
            n += len(self.chunks[n])
        return np.concatenate(parts) if parts else np.zeros((0, N_CHANNELS))

    def _handler(self):
        fb = self

        class H(BaseHTTPRequestHandler):
            def log_message(self, *a):
                pass

            def _send(self, code, obj=None):
                body = b"" if obj is None else json.dumps(obj).encode()
                self.send_response(code)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(body)))
                self.end_headers()
                self.wfile.write(body)

            def do_POST(self):
                u = urlparse(self.path)
                body = self.rfile.read(int(self.headers.get("Content-Length", 0)))
                if self.headers.get("Authorization") != f"Bearer {fb.token}":
                    return self._send(401, {"detail": "bad engine token"})
                p = u.path.removeprefix("/api/v1/engine")
                with fb.lock:
                    fb.calls.append(("POST", p))
                    if p == "/register":
                        return self._send(200, {"engine_id": 7})
                    if p == "/claim":
                        if fb.jobs:
                            return self._send(200, fb.jobs.pop(0))
                        return self._send(204)
                    if p == "/heartbeat":
                        fb.heartbeats += 1
                        return self._send(200, {"abort": fb.abort_reason is not None,
                                                "reason": fb.abort_reason})
                    parts = p.strip("/").split("/")
                    run_id, what = int(parts[1]), parts[2]
                    if what == "start":
                        fb.started[run_id] = json.loads(body)
                        return self._send(200, {})
                    if what == "samples":
                        start = int(parse_qs(u.query)["start"][0])
                        a = np.frombuffer(body, dtype="<f8").reshape(-1, N_CHANNELS)
                        fb.chunks[start] = a.copy()
                        return self._send(200, {"abort": fb.abort_reason is not None,
                                                "reason": fb.abort_reason, "stored_until": fb.stored_until()})
                    if what == "finish":
                        if run_id in fb.finished:
                            return self._send(409, {"detail": "already final"})
                        fb.finished[run_id] = json.loads(body)
                        return self._send(200, {})
                return self._send(404, {"detail": "not found"})

        return H

    def up(self):
        ThreadingHTTPServer.allow_reuse_address = True
        self.server = ThreadingHTTPServer(("127.0.0.1", self.port), self._handler())
        self.server.daemon_threads = True
        self.thread = threading.Thread(target=self.server.serve_forever, kwargs={"poll_interval": 0.05},
                                       daemon=True)
        self.thread.start()

    def down(self):
        self.server.shutdown()
        self.server.server_close()
        self.thread.join()

    def close(self):
        self.down()
