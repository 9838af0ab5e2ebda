"""End to end: backend, engine and rig emulator as real processes; an experiment queued over
REST, followed on the WebSocket, its CSV downloaded, its indices equal to ``qftlab simulate``.
Then the failure cases: the engine killed (-9) mid-run, the backend stopped for a few seconds."""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import time

import numpy as np
import pytest
from e2e_procs import ADMIN_PW, Service
from support.procs import QFTLAB, wait_for
from websockets.sync.client import connect

pytestmark = pytest.mark.slow


@pytest.fixture
def service(tmp_path):
    svc = Service(tmp_path, heartbeat_timeout=float(os.environ.get("E2E_HEARTBEAT", "5")))
    try:
        yield svc
    finally:
        svc.stop()


def _csv(svc, run_id) -> tuple[list[str], np.ndarray]:
    r = svc.http.get(f"/runs/{run_id}/signals.csv", headers=svc.headers)
    r.raise_for_status()
    head, _, body = r.text.partition("\n")
    return head.split(","), np.loadtxt(io.StringIO(body), delimiter=",", ndmin=2)


def _queue(svc, **spec) -> int:
    r = svc.http.post("/experiments", headers=svc.headers, json=spec)
    assert r.status_code == 201, r.text
    return r.json()["run_ids"][0]


def test_queue_follow_download_and_match_simulate(service, tmp_path):
    svc = service.start()
    spec = {"record": "elcentro", "scale": 0.4, "controller": "clipped-qft", "dt": 5e-4, "duration": 4.0,
            "rig": "virtual", "mode": "fast"}
    run_id = _queue(svc, **spec)
    token = svc.headers["Authorization"].split()[1]
    msgs = []
    with connect(f"ws://127.0.0.1:{svc.port}/api/v1/runs/{run_id}/live?token={token}", open_timeout=30) as ws:
        while True:
            m = json.loads(ws.recv(timeout=60))
            msgs.append(m)
            if m["type"] == "end":
                break
    kinds = [m["type"] for m in msgs]
    assert kinds[0] == "status" and kinds[-1] == "end"
    run = svc.run(run_id)
    assert msgs[-1]["state"] == "completed", (run["state"], run["reason"], svc.engine.text()[-3000:],
                                              svc.backend.text()[-3000:])
    samples = [m for m in msgs if m["type"] == "samples"]
    assert samples and all(m["decimation"] == 10 for m in samples)
    shown = sorted({m["start"] + i * m["decimation"] for m in samples for i in range(len(m["data"]))})
    assert len(shown) >= 0.9 * 8001 / 10                     # the display stream covered the run
    run = svc.run(run_id)
    assert run["state"] == "completed" and run["stored_until"] == run["n_steps"] + 1 == 8001

    head, data = _csv(svc, run_id)
    assert head[0] == "t [s]" and len(data) == 8001
    np.testing.assert_allclose(np.diff(data[:, 0]), 5e-4, rtol=1e-9)

    sim_csv = tmp_path / "sim.csv"
    args = ["simulate", "--record", "elcentro", "--scale", "0.4", "--controller", "clipped-qft",
            "--dt", "5e-4", "--duration", "4", "--json", "--csv", str(sim_csv)]
    out = subprocess.run(QFTLAB + args,
                         capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    sim = json.loads(out.stdout)
    got = svc.http.get(f"/runs/{run_id}/indices", headers=svc.headers).json()["indices"]
    for k in ("J1", "J2", "J3", "J4", "J5", "J6"):
        assert got[k] == pytest.approx(sim["indices"][k], rel=1e-9, abs=1e-12), k
    sim_data = np.loadtxt(sim_csv, delimiter=",", skiprows=1)
    np.testing.assert_allclose(data, sim_data, rtol=1e-9, atol=1e-12)
    # the Python client sees the same
    from qftlab.client import ApiError, Client

    with Client(svc.url, username="admin", password=ADMIN_PW) as c:
        assert c.wait(run_id, timeout=10)["state"] == "completed"
        assert c.indices(run_id) == got
        path = c.download_csv(run_id, tmp_path / "client.csv", channels=["t", "x1"])
        np.testing.assert_array_equal(np.loadtxt(path, delimiter=",", skiprows=1), data[:, [0, 2]])
        with pytest.raises(ApiError) as exc:
            c.submit({"record": "atlantis"})
        assert exc.value.status == 422 and "atlantis" in exc.value.detail
        verdict = c.check({"record": "elcentro", "duration": 2.0, "limits": {"stroke_m": 1e-5}})
        assert verdict["ok"] is False and verdict["hardware"] is False and verdict["queueable"] is True
        assert any("stroke" in v for v in verdict["violations"])
    # the Table-2 export has the run
    t2 = svc.http.get(f"/runs/indices.csv?ids={run_id}", headers=svc.headers).text.splitlines()
    assert t2[1].startswith(f"{run_id},elcentro,0.4,clipped-qft,completed,")


def test_engine_killed_mid_run_is_failed_with_every_sample_kept(tmp_path):
    # 10 s: on a loaded 2-core box a live realtime engine can go quiet for seconds
    svc = Service(tmp_path, heartbeat_timeout=10.0)
    try:
        svc.start()
        run_id = _queue(svc, record="elcentro", controller="clipped-qft", duration=12.0, mode="realtime")
        wait_for(lambda: svc.run(run_id)["stored_until"] > 1000, 60,
                 lambda: f"the run to stream samples: {svc.run(run_id)}\n{svc.engine.text()[-2000:]}")
        os.kill(svc.engine.pid, signal.SIGKILL)
        svc.engine.wait(10)
        t_kill = time.monotonic()
        run = wait_for(lambda: (r := svc.run(run_id))["state"] != "running" and r, 60, "the run to fail")
        assert time.monotonic() - t_kill >= 8.0          # only after the heartbeat timeout (10 s)
        assert run["state"] == "failed" and run["reason"] == "engine heartbeat lost"
        _, data = _csv(svc, run_id)
        assert len(data) == run["stored_until"] > 1000
        np.testing.assert_allclose(np.diff(data[:, 0]), 5e-4, rtol=1e-9)   # contiguous, no gap
        assert data[0, 0] == 0.0
        # never re-queued
        assert svc.http.get("/runs?state=queued", headers=svc.headers).json()["count"] == 0
    finally:
        svc.stop()


def test_backend_down_for_seconds_mid_run_loses_nothing(tmp_path):
    # a generous heartbeat timeout: on a loaded box the restarted backend can be slow to answer;
    # what is tested is that no sample is lost across the outage
    svc = Service(tmp_path, heartbeat_timeout=15.0)
    try:
        _backend_down(svc)
    finally:
        svc.stop()


def _backend_down(svc):
    svc.start()
    run_id = _queue(svc, record="elcentro", controller="passive-on", duration=10.0, mode="realtime")
    wait_for(lambda: svc.run(run_id)["stored_until"] > 1000, 60, "the run to stream samples")
    svc.stop_backend()
    time.sleep(3.0)
    svc.start_backend()
    run = wait_for(lambda: (r := svc.run(run_id))["state"] not in ("running", "queued") and r, 120,
                   "the run to finish")
    assert run["state"] == "completed", (run["state"], run["reason"], svc.engine.text()[-2000:])
    assert run["stored_until"] == run["n_steps"] + 1 == 20001
    _, data = _csv(svc, run_id)
    assert len(data) == 20001
    np.testing.assert_allclose(np.diff(data[:, 0]), 5e-4, rtol=1e-9)
    assert svc.http.get(f"/runs/{run_id}/indices", headers=svc.headers).status_code == 200
