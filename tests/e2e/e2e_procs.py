"""The real processes of the service (backend, engine, rig emulator), started and waited for."""

from __future__ import annotations

import contextlib
import os
import secrets
import socket
from pathlib import Path

import httpx
from support.procs import QFTLAB, Proc, free_port, stop_all

ADMIN_PW = "e2e-admin-password"
PG_URL = "postgresql://postgres@127.0.0.1:5432/test"


@contextlib.contextmanager
def postgres_schema():
    """A fresh schema on the test Postgres server, dropped after; yields the DATABASE_URL that
    puts a backend process in it (libpq ``options=-csearch_path=...``)."""
    import sqlalchemy as sa

    schema = f"e2e_{secrets.token_hex(6)}"
    admin = sa.create_engine(PG_URL.replace("postgresql://", "postgresql+psycopg://"),
                             isolation_level="AUTOCOMMIT")
    with admin.connect() as c:
        c.execute(sa.text(f'CREATE SCHEMA "{schema}"'))
    try:
        yield f"{PG_URL}?options=-csearch_path%3D{schema}"
    finally:
        with admin.connect() as c:
            c.execute(sa.text(f'DROP SCHEMA "{schema}" CASCADE'))
        admin.dispose()


class Service:
    """backend (``qftlab serve --no-engine``) + rig emulator + engine, as real processes (each a
    :class:`support.procs.Proc`: ``svc.engine.text()`` is its output so far)."""

    def __init__(self, home: Path, heartbeat_timeout: float = 5.0, database_url: str | None = None,
                 lab_timing: bool = False):
        self.home = home
        # The lab's own timing (a 10 ms rig watchdog, a 10-step measurement timeout) trips a run
        # at the first 5 ms stall of a loaded CI box: a real safety outcome, but not what these
        # tests are about (the service's logic). They get a tolerant rig unless asked
        # (``lab_timing=True``); the timing itself is tested by tests/engine and benchmarks/.
        self.lab_timing = lab_timing
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.env = {**os.environ, "QFTLAB_HOME": str(home), "FIRST_ADMIN_PASSWORD": ADMIN_PW,
                    "ENGINE_HEARTBEAT_TIMEOUT": str(heartbeat_timeout), "PYTHONUNBUFFERED": "1"}
        self.env.pop("DATABASE_URL", None)
        if database_url:   # e.g. `postgres_schema()`'s; default: SQLite under home
            self.env["DATABASE_URL"] = database_url
        self.backend = self.engine = self.emulator = None
        self.http = httpx.Client(base_url=self.url + "/api/v1", timeout=30)

    def _spawn(self, args) -> Proc:
        return Proc(QFTLAB + args, env=self.env, cwd=self.home)

    def start_backend(self):
        self.backend = self._spawn(["serve", "--no-engine", "--port", str(self.port), "--home",
                                    str(self.home)])
        self.backend.wait_line("qftlab serving on", 180)   # imports alone take 45 s on a loaded box

    def stop_backend(self):
        """SIGTERM; it must exit within 20 s (``subprocess.TimeoutExpired`` otherwise)."""
        self.backend.terminate()
        self.backend.wait(20)

    def login(self) -> dict:
        r = self.http.post("/auth/token", data={"username": "admin", "password": ADMIN_PW})
        r.raise_for_status()
        self.headers = {"Authorization": f"Bearer {r.json()['access_token']}"}
        return self.headers

    def start_engine(self, name="e2e-engine"):
        rig_port = free_port(socket.SOCK_DGRAM)
        timing = [] if self.lab_timing else ["--watchdog-ms", "3000"]
        self.emulator = self._spawn(["rig-emulator", "--port", str(rig_port), *timing])
        self.emulator.wait_line("rig-emulator listening on", 180)
        tok = self.http.post("/engines/tokens", headers=self.headers, json={"name": name})
        tok.raise_for_status()
        token_file = self.home / "engine-token"
        token_file.write_text(tok.json()["token"] + "\n")
        self.engine = self._spawn(["engine", "--backend", self.url, "--token-file", str(token_file),
                                   "--name", name, "--rig", f"virtual,emulator=network:127.0.0.1:{rig_port}"
                                   + ("" if self.lab_timing else "+timeout_steps=4000"),
                                   "--work-dir", str(self.home / "engine")])
        self.engine.wait_line("engine registered as", 180)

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
        stop_all([self.engine, self.emulator, self.backend], timeout=15)
        self.http.close()
