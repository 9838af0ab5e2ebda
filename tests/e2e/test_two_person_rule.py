"""The two-person rule with real processes (backend, engine, rig emulator): a rig set to need a
second operator's approval holds its hardware runs back from the running engine until an operator
other than the submitter approves; then the engine claims and completes it (issue 14)."""

from __future__ import annotations

import contextlib
import time

import pytest
from e2e_procs import Service
from support.procs import wait_for

pytestmark = pytest.mark.slow

WAIT_S = 6.0   # the engine polls for work every ~0.5 s: a claimable run would start well within this


def _operator(svc, name: str) -> dict:
    r = svc.http.post("/users", headers=svc.headers,
                      json={"username": name, "password": f"{name}-password", "role": "operator"})
    assert r.status_code == 201, r.text
    r = svc.http.post("/auth/token", data={"username": name, "password": f"{name}-password"})
    r.raise_for_status()
    return {"Authorization": f"Bearer {r.json()['access_token']}"}


def test_a_hardware_run_waits_for_a_second_operator(tmp_path, database_url):
    svc = Service(tmp_path, heartbeat_timeout=30.0, database_url=database_url)
    with contextlib.ExitStack() as stack:
        stack.callback(svc.stop)
        svc.start()
        r = svc.http.put("/rigs/emulator/settings", headers=svc.headers, json={"two_person": True})
        assert r.status_code == 200 and r.json()["two_person"] is True, r.text
        submitter, second = _operator(svc, "op-one"), _operator(svc, "op-two")
        r = svc.http.post("/experiments", headers=submitter, json={
            "record": "elcentro", "controller": "passive-on", "duration": 1.0, "mode": "realtime",
            "rig": "emulator"})
        assert r.status_code == 201, r.text
        run_id = r.json()["run_ids"][0]
        # the engine is online and polling, yet the run is not claimed
        t_end = time.monotonic() + WAIT_S
        while time.monotonic() < t_end:
            assert svc.run(run_id)["state"] == "queued", svc.engine.text()[-2000:]
            time.sleep(0.5)
        # a virtual run queued meanwhile goes past it
        virt = svc.http.post("/experiments", headers=submitter, json={
            "record": "elcentro", "controller": "passive-on", "duration": 0.5}).json()["run_ids"][0]
        wait_for(lambda: svc.run(virt)["state"] == "completed", 120, "the virtual run to complete")
        assert svc.run(run_id)["state"] == "queued"
        r = svc.http.post(f"/runs/{run_id}/approve", headers=submitter)
        assert r.status_code == 403 and "second operator" in r.json()["detail"], r.text
        r = svc.http.post(f"/runs/{run_id}/approve", headers=second)
        assert r.status_code == 200, r.text
        run = wait_for(lambda: (x := svc.run(run_id))["state"] not in ("queued", "running") and x, 180,
                       lambda: f"the approved run to finish\n{svc.engine.text()[-2000:]}")
        assert run["state"] == "completed", (run.get("reason"), svc.engine.text()[-3000:])
        assert run["approved_by"] is not None and run["stored_until"] == run["n_steps"] + 1
        entries = svc.http.get("/audit", headers=svc.headers, params={"action": "run.approve"}).json()["data"]
        assert any(e["target"] == f"run:{run_id}" and "op-two" in e["actor"] for e in entries), entries
