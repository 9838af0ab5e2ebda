"""``qftlab serve`` as ``make run`` starts it on a fresh checkout: SQLite under ./var, the admin
created with its password printed once, an engine token in ./var/engine-token, a child engine
and rig emulator that register, and all of it stopped on exit."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest
from support.procs import QFTLAB, Proc, free_port, wait_for

pytestmark = pytest.mark.slow


def _procs_mentioning(text: str) -> list[int]:
    pids = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if text in (d / "cmdline").read_bytes().decode(errors="replace"):
                    pids.append(int(d.name))
            except OSError:
                pass
    return pids


def test_serve_fresh_start_and_stop(tmp_path):
    port = free_port()
    env = {k: v for k, v in os.environ.items() if k not in ("QFTLAB_HOME", "DATABASE_URL",
                                                            "FIRST_ADMIN_PASSWORD")}
    env["PYTHONUNBUFFERED"] = "1"
    proc = Proc(QFTLAB + ["serve", "--port", str(port)], cwd=tmp_path, env=env)
    try:
        proc.wait_line("engine registered as", 120)
        out = proc.text()
        m = re.search(r"created admin user 'admin' with password (\S+)", out)
        assert m, out
        assert "rig-emulator listening on" in out and (tmp_path / "var" / "qftlab.db").exists()
        assert (tmp_path / "var" / "engine-token").stat().st_mode & 0o077 == 0
        http = httpx.Client(base_url=f"http://127.0.0.1:{port}/api/v1", timeout=30)
        tok = http.post("/auth/token", data={"username": "admin",
                                             "password": m.group(1)}).json()["access_token"]
        engines = http.get("/engines", headers={"Authorization": f"Bearer {tok}"}).json()["data"]
        assert engines[0]["state"] == "online"
        assert {r["name"] for r in engines[0]["rigs"]} == {"virtual", "emulator"}
        assert len(_procs_mentioning(str(tmp_path / "var" / "engine-token"))) == 1     # the engine child
        http.close()
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(30)
    wait_for(lambda: not _procs_mentioning(str(tmp_path / "var" / "engine-token")), 20,
             "the children to stop")
    # a second start reuses the database and the token: no new admin password
    proc = Proc(QFTLAB + ["serve", "--port", str(port), "--no-engine"], cwd=tmp_path, env=env)
    try:
        proc.wait_line("qftlab serving on", 120)
        time.sleep(0.2)
        assert "created admin" not in proc.text()
    finally:
        proc.terminate()
        proc.wait(30)


def test_serve_bad_port_is_one_line_exit_2(tmp_path):
    r = subprocess.run([sys.executable, "-m", "qftlab", "serve", "--port", "99999"], cwd=tmp_path,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0 and "--port" in r.stderr
