"""Start the real processes of the service (backend, engine, rig emulator) and wait for them."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx

from qftlab.proc import die_with_parent

ROOT = Path(__file__).resolve().parents[2]
PY = [sys.executable, "-m", "qftlab"]
ADMIN_PW = "e2e-admin-password"


def free_port(kind=socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(cond, timeout: float, what: str, interval: float = 0.1):
    t0 = time.monotonic()
    while True:
        try:
            v = cond()
        except (httpx.HTTPError, OSError):
            v = None
        if v:
            return v
        if time.monotonic() - t0 > timeout:
            raise AssertionError(f"timed out after {timeout:.0f} s waiting for "
                                 f"{what() if callable(what) else what}")
        time.sleep(interval)


OUTPUT: dict[int, list[str]] = {}


def _drain(proc: subprocess.Popen) -> None:
    """Keep reading the process's output (so a full pipe never blocks it), kept in OUTPUT."""
    lines = OUTPUT.setdefault(proc.pid, [])
    for line in proc.stdout:
        lines.append(line)


def wait_line(proc: subprocess.Popen, needle: str, timeout: float) -> str:
    """Wait until the process printed a line containing ``needle``."""
    if proc.pid not in OUTPUT:
        threading.Thread(target=_drain, args=(proc,), daemon=True).start()
        OUTPUT.setdefault(proc.pid, [])
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        for line in list(OUTPUT[proc.pid]):
            if needle in line:
                return line
        if proc.poll() is not None and time.monotonic() - t0 > 0.5:
            break
        time.sleep(0.05)
    raise AssertionError(f"no {needle!r} line from {proc.args[3:5]}; output: {output(proc)[-3000:]}")


def output(proc) -> str:
    return "".join(OUTPUT.get(proc.pid, []))


class Service:
    """backend (``qftlab serve --no-engine``) + rig emulator + engine, as real processes."""

    def __init__(self, home: Path, heartbeat_timeout: float = 5.0):
        self.home = home
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.env = {**os.environ, "QFTLAB_HOME": str(home), "FIRST_ADMIN_PASSWORD": ADMIN_PW,
                    "ENGINE_HEARTBEAT_TIMEOUT": str(heartbeat_timeout), "PYTHONUNBUFFERED": "1"}
        self.backend = self.engine = self.emulator = None
        self.http = httpx.Client(base_url=self.url + "/api/v1", timeout=30)

    def _spawn(self, args):
        return subprocess.Popen(PY + args, cwd=self.home, env=self.env, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True, preexec_fn=die_with_parent)

    def start_backend(self):
        self.backend = self._spawn(["serve", "--no-engine", "--port", str(self.port), "--home",
                                    str(self.home)])
        wait_line(self.backend, "qftlab serving on", 60)

    def stop_backend(self):
        self.backend.terminate()
        self.backend.wait(timeout=20)

    def login(self) -> dict:
        r = self.http.post("/auth/token", data={"username": "admin", "password": ADMIN_PW})
        r.raise_for_status()
        self.headers = {"Authorization": f"Bearer {r.json()['access_token']}"}
        return self.headers

    def start_engine(self, name="e2e-engine"):
        rig_port = free_port(socket.SOCK_DGRAM)
        self.emulator = self._spawn(["rig-emulator", "--port", str(rig_port)])
        wait_line(self.emulator, "rig-emulator listening on", 60)
        tok = self.http.post("/engines/tokens", headers=self.headers, json={"name": name})
        tok.raise_for_status()
        token_file = self.home / "engine-token"
        token_file.write_text(tok.json()["token"] + "\n")
        self.engine = self._spawn(["engine", "--backend", self.url, "--token-file", str(token_file),
                                   "--name", name, "--rig", f"virtual,emulator=network:127.0.0.1:{rig_port}",
                                   "--work-dir", str(self.home / "engine")])
        wait_line(self.engine, "engine registered as", 60)

    def start(self):
        self.start_backend()
        self.login()
        self.start_engine()
        return self

    def run(self, run_id: int) -> dict:
        r = self.http.get(f"/runs/{run_id}", headers=self.headers)
        r.raise_for_status()
        return r.json()

    def stop(self):
        for p in (self.engine, self.emulator, self.backend):
            if p is not None and p.poll() is None:
                p.terminate()
        for p in (self.engine, self.emulator, self.backend):
            if p is not None:
                try:
                    p.wait(timeout=15)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
                if p.stdout:
                    p.stdout.close()
        self.http.close()
