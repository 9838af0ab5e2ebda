"""``qftlab serve`` supervises its children: a real serve, its engine and then its rig emulator
killed -9; /health says ``degraded`` naming the component, ``ok`` again once it is restarted (with
backoff), and a run queued afterwards on the emulator completes."""

from __future__ import annotations

import os
import re
import signal

import httpx
import pytest
from e2e_procs import ADMIN_PW
from support.procs import QFTLAB, Proc, free_port, wait_for

pytestmark = pytest.mark.slow


@pytest.fixture
def serve(tmp_path):
    port = free_port()
    env = {k: v for k, v in os.environ.items() if k not in ("QFTLAB_HOME", "DATABASE_URL")}
    env.update(PYTHONUNBUFFERED="1", FIRST_ADMIN_PASSWORD=ADMIN_PW, ENGINE_HEARTBEAT_TIMEOUT="5")
    # without the study runner (its own test is elsewhere): the engine and the emulator only
    proc = Proc(QFTLAB + ["serve", "--port", str(port), "--study-workers", "0"], cwd=tmp_path, env=env)
    http = httpx.Client(base_url=f"http://127.0.0.1:{port}/api/v1", timeout=30)
    try:
        proc.wait_line("engine registered as", 180)
        r = http.post("/auth/token", data={"username": "admin", "password": ADMIN_PW})
        http.headers["Authorization"] = f"Bearer {r.json()['access_token']}"
        yield proc, http
    finally:
        http.close()
        proc.send_signal(signal.SIGINT)   # serve stops its children itself
        try:
            proc.wait(30)
        finally:
            proc.stop()


def _health(http) -> dict:
    return http.get("/health").json()


def _kill_and_see_it_restarted(proc, http, name: str) -> dict:
    before = _health(http)
    assert before["status"] == "ok", before
    comp = before["components"][name]
    os.kill(comp["pid"], signal.SIGKILL)
    down = wait_for(lambda: (h := _health(http))["status"] == "degraded" and h, 10,
                    f"health to say degraded after {name} was killed")
    assert down["components"][name]["state"] in ("restarting", "starting"), down
    assert all(c["state"] == "running" for n, c in down["components"].items() if n != name), down
    up = wait_for(lambda: (h := _health(http))["status"] == "ok" and h, 120,
                  lambda: f"{name} to be restarted: {_health(http)}\n{proc.text()[-2000:]}")
    c = up["components"][name]
    assert c["restarts"] == comp["restarts"] + 1 and c["pid"] != comp["pid"]
    assert c["last_exit"] == "killed by signal 9 (SIGKILL)"
    return up


def _run_on_the_emulator(http) -> dict:
    r = http.post("/experiments", json={"record": "elcentro", "controller": "clipped-qft", "rig": "emulator",
                                        "duration": 2.0, "mode": "realtime"})
    assert r.status_code == 201, r.text
    run_id = r.json()["run_ids"][0]
    return wait_for(lambda: (run := http.get(f"/runs/{run_id}").json())["state"] in
                    ("completed", "failed", "aborted") and run, 120, f"run {run_id} to end")


def test_a_killed_engine_or_emulator_is_restarted_and_health_says_so(serve):
    proc, http = serve
    h = _health(http)
    assert h["status"] == "ok" and set(h["components"]) == {"engine", "rig-emulator"}, h

    _kill_and_see_it_restarted(proc, http, "engine")
    run = _run_on_the_emulator(http)
    assert run["state"] == "completed", run

    _kill_and_see_it_restarted(proc, http, "rig-emulator")
    # killed again soon after: the backoff doubles
    _kill_and_see_it_restarted(proc, http, "rig-emulator")
    delays = re.findall(r"rig-emulator killed by signal 9 \(SIGKILL\); restarting in (\S+) s", proc.text())
    assert [float(d) for d in delays] == [0.5, 1.0], delays
    run = _run_on_the_emulator(http)
    assert run["state"] == "completed", run
    assert run["telemetry"]["measurement_timeout_ms"] == 200
