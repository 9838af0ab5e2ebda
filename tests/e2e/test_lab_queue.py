"""EMERGENCY STOP with real processes (backend, engine, rig emulator), on SQLite and on Postgres:
during a realtime run with three more queued, one e-stop call aborts the running run (its
samples kept; the engine heard it on its command channel), no other run starts for 10 s, the
queue reads ``held``; arming with a reason starts the next run.

This is the finding of issue 14 reproduced: before the queue had a state, the next queued run
was claimed 0.28 s after the e-stop."""

from __future__ import annotations

import contextlib
import time

import numpy as np
import pytest
from e2e_procs import ADMIN_PW, Service
from support.procs import wait_for

pytestmark = pytest.mark.slow

HOLD_S = 10.0


def _queue(svc, duration: float) -> int:
    spec = {"record": "elcentro", "controller": "clipped-qft", "duration": duration, "mode": "realtime",
            "rig": "virtual"}
    r = svc.http.post("/experiments", headers=svc.headers, json=spec)
    assert r.status_code == 201, r.text
    return r.json()["run_ids"][0]


def _states(svc, ids) -> list[str]:
    return [svc.run(i)["state"] for i in ids]


def test_estop_holds_the_queue_until_armed(tmp_path, database_url):
    # a generous heartbeat timeout: on a loaded 2-core box a live engine can go quiet for seconds
    svc = Service(tmp_path, heartbeat_timeout=30.0, database_url=database_url)
    with contextlib.ExitStack() as stack:
        stack.callback(svc.stop)
        svc.start()
        svc.engine.wait_line("command channel connected", 120)
        first = _queue(svc, 30.0)
        rest = [_queue(svc, 1.0) for _ in range(3)]
        wait_for(lambda: svc.run(first)["stored_until"] > 1000, 120,
                 lambda: f"the first run to stream: {svc.run(first)}\n{svc.engine.text()[-2000:]}")
        r = svc.http.post("/queue/estop", headers=svc.headers)          # one call, no confirmation
        assert r.status_code == 200, r.text
        assert r.json()["state"] == "held" and r.json()["aborted_runs"] == [first]
        run = wait_for(lambda: (x := svc.run(first))["state"] != "running" and x, 30, "the run to stop")
        assert run["state"] == "aborted" and "e-stop" in run["reason"], run
        assert run["telemetry"]["estop"]["source"] == "command channel", run["telemetry"]["estop"]
        # the samples up to the trip are kept, contiguous
        csv = svc.http.get(f"/runs/{first}/signals.csv", headers=svc.headers).text.splitlines()
        assert len(csv) - 1 == run["stored_until"] == run["trip_step"] + 1 > 1000
        t = np.array([float(line.split(",")[0]) for line in csv[1:]])
        np.testing.assert_allclose(np.diff(t), 5e-4, rtol=1e-9)
        # nothing else starts while held
        t_end = time.monotonic() + HOLD_S
        while time.monotonic() < t_end:
            assert _states(svc, rest) == ["queued"] * 3, svc.engine.text()[-2000:]
            time.sleep(0.5)
        q = svc.http.get("/queue", headers=svc.headers).json()
        assert q["state"] == "held" and q["by"] == "user:admin"
        # re-armed with a reason (through the Python client): the next run starts
        from qftlab.client import ApiError, Client

        with Client(svc.url, username="admin", password=ADMIN_PW) as c:
            assert c.queue_state()["state"] == "held"
            with pytest.raises(ApiError) as exc:
                c.arm("  ")
            assert exc.value.status == 422 and "reason" in exc.value.detail
            assert c.arm("rig inspected")["state"] == "armed"
        wait_for(lambda: svc.run(rest[0])["state"] in ("running", "completed"), 60,
                 lambda: f"the next run to start: {_states(svc, rest)}\n{svc.engine.text()[-2000:]}")
        wait_for(lambda: _states(svc, rest) == ["completed"] * 3, 180,
                 lambda: f"the queue to run: {_states(svc, rest)}")
