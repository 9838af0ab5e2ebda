"""Re-running a completed virtual fast run through the real service (backend, engine, emulator
processes) reproduces it bit for bit, and both runs' stored provenance says so."""

from __future__ import annotations

import numpy as np
import pytest
from e2e_procs import Service
from support.procs import wait_for

pytestmark = pytest.mark.slow

FINAL = {"completed", "failed", "aborted", "cancelled"}


def _wait_final(svc, run_id) -> dict:
    wait_for(lambda: svc.run(run_id)["state"] in FINAL, 240, f"run {run_id} to end")
    run = svc.run(run_id)
    assert run["state"] == "completed", (run["reason"], svc.engine.text()[-3000:])
    return run


def _samples(svc, run_id) -> np.ndarray:
    r = svc.http.get(f"/runs/{run_id}/signals", headers=svc.headers, params={"max_points": 200000})
    r.raise_for_status()
    body = r.json()
    assert body["decimation"] == 1
    return np.array(body["data"], dtype=float)   # JSON floats round-trip float64 exactly


def test_rerun_of_a_virtual_fast_run_is_bit_identical(tmp_path):
    svc = Service(tmp_path)
    try:
        svc.start()
        spec = {"name": "reproduce me", "record": "elcentro", "scale": 0.4, "controller": "clipped-qft",
                "dt": 5e-4, "duration": 2.0, "rig": "virtual", "mode": "fast",
                "realism": {"lvdt_noise_m": 1e-5, "loadcell_noise_n": 5.0}}
        r = svc.http.post("/experiments", headers=svc.headers, json=spec)
        assert r.status_code == 201, r.text
        first = _wait_final(svc, r.json()["run_ids"][0])

        r = svc.http.post(f"/runs/{first['id']}/rerun", headers=svc.headers)
        assert r.status_code == 201, r.text
        again = r.json()
        assert again["name"] == f"rerun of #{first['id']} (reproduce me)"
        second = _wait_final(svc, again["run_id"])
        assert second["experiment_name"] == again["name"]
        assert second["experiment_id"] != first["experiment_id"]
        assert second["spec"] == first["spec"]

        a, b = _samples(svc, first["id"]), _samples(svc, second["id"])
        assert a.shape == b.shape == (4001, a.shape[1])
        assert np.array_equal(a, b)                      # bit-identical, not just close
        assert first["indices"] == second["indices"] and first["indices"]

        p1, p2 = first["provenance"], second["provenance"]
        for key in ("spec_sha256", "record_sha256", "ground_accel_sha256", "snapshot_sha256",
                    "qftlab", "numpy", "scipy", "numba", "git_commit"):
            assert key in p1 and p1[key] == p2[key], key
        assert len(p1["record_sha256"]) == 64 and p1["qftlab"]
        # the engine runs from this checkout: it read the commit (a git worktree)
        assert p1["git_commit"] and len(p1["git_commit"]) == 40
    finally:
        svc.stop()
