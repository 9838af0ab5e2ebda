"""Finished runs with real simulated signals, for the export, report and notice tests."""

from __future__ import annotations

import functools

import numpy as np
from bt_utils import queue

from rt_engine.core.channels import CHANNEL_NAMES
from rt_engine.core.model.ground_motion import load_record
from rt_engine.core.params import SimulationParams
from rt_engine.core.simulate import simulate

API = "/api/v1"
SNAPSHOT = {"dt": 5e-4, "software": {"qftlab": "0.1.0", "numpy": "2"},
            "provenance": {"git_commit": "abc123", "spec_sha256": "f" * 64}}


@functools.cache
def simulated():
    """A real 1.5 s simulated run of El Centro with the model-based QFT (the report's figures
    and indices come from real dynamics)."""
    return simulate(load_record("elcentro", 0.4), SimulationParams(controller="model-qft"), duration=1.5)


def finished_run(client, admin, eng_h, engine_id, signals, indices, controller="model-qft",
                 chunk=700, state="completed", trip_step=None) -> int:
    queue(client, admin, controller=controller, duration=1.5)
    r = client.post(f"{API}/engine/claim", headers=eng_h, json={"engine_id": engine_id})
    assert r.status_code == 200, r.text
    rid = r.json()["run_id"]
    r = client.post(f"{API}/engine/runs/{rid}/start", headers=eng_h,
                    json={"snapshot": SNAPSHOT, "n_steps": len(signals), "channels": list(CHANNEL_NAMES)})
    for s in range(0, len(signals), chunk):
        r = client.post(f"{API}/engine/runs/{rid}/samples?start={s}",
                        headers={**eng_h, "Content-Type": "application/octet-stream"},
                        content=np.ascontiguousarray(signals[s:s + chunk], "<f8").tobytes())
        assert r.status_code == 200, r.text
    r = client.post(f"{API}/engine/runs/{rid}/finish", headers=eng_h,
                    json={"state": state, "n_samples": len(signals), "indices": indices,
                          "trip_step": trip_step, "telemetry": {"deadline_misses": 0, "mean_step_us": 12.5}})
    assert r.status_code == 200, r.text
    return rid


