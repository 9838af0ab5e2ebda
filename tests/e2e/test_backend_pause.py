"""Issue 11, finding 3: a pause of the backend (SIGSTOP: a VM hiccup, a debugger, swap) failed
healthy runs "engine heartbeat lost" (2/2 at 6 s, 5/8 at 8 s). With real processes -- the backend
(`qftlab serve --no-engine`, the default 5 s heartbeat timeout) and `qftlab engine --backend` --
the backend is stopped 5, 10 and 30 s in the middle of a realtime run: the engine keeps running
and spilling, the backend gives every run a full timeout of grace after its stall, and the run
completes with every sample."""

from __future__ import annotations

import io
import os
import signal
import time

import numpy as np
import pytest
from e2e_procs import Service
from support.procs import wait_for

pytestmark = pytest.mark.slow

DURATION = 15.0   # s of realtime run: the 30 s pause outlasts it (the engine finishes meanwhile)


@pytest.mark.parametrize("pause_s", [5.0, 10.0, 30.0])
def test_backend_paused_mid_run_loses_nothing(tmp_path, pause_s):
    svc = Service(tmp_path)                       # ENGINE_HEARTBEAT_TIMEOUT 5 s, the default
    try:
        svc.start()
        r = svc.http.post("/experiments", headers=svc.headers, json={
            "record": "elcentro", "controller": "passive-on", "duration": DURATION, "mode": "realtime"})
        assert r.status_code == 201, r.text
        run_id = r.json()["run_ids"][0]
        wait_for(lambda: svc.run(run_id)["stored_until"] > 2000, 120,
                 lambda: f"the run to stream samples: {svc.run(run_id)}\n{svc.engine.text()[-2000:]}")
        os.kill(svc.backend.pid, signal.SIGSTOP)
        t0 = time.monotonic()
        try:
            time.sleep(pause_s)
        finally:
            os.kill(svc.backend.pid, signal.SIGCONT)
        stopped = time.monotonic() - t0
        run = wait_for(lambda: (r := svc.run(run_id))["state"] not in ("running", "queued") and r, 240,
                       "the run to finish")
        assert run["state"] == "completed", (stopped, run["state"], run["reason"], svc.engine.text()[-2000:])
        n = int(DURATION / 5e-4) + 1
        assert run["stored_until"] == run["n_steps"] + 1 == n
        r = svc.http.get(f"/runs/{run_id}/signals.csv", headers=svc.headers)
        data = np.loadtxt(io.StringIO(r.text.partition("\n")[2]), delimiter=",", ndmin=2)
        assert len(data) == n and data[0, 0] == 0.0
        np.testing.assert_allclose(np.diff(data[:, 0]), 5e-4, rtol=1e-9)   # every sample, no gap
        assert svc.http.get(f"/runs/{run_id}/indices", headers=svc.headers).status_code == 200
        print(f"\nbackend stopped {stopped:.1f} s mid-run: {run['state']}, {run['stored_until']} samples")
    finally:
        svc.stop()
