"""The engine API (contracts.md §3): claim, heartbeat, start, samples (idempotent), finish."""

from __future__ import annotations

import numpy as np
from bt_utils import queue, rows, run_to_running, send

from rt_engine.core.channels import CHANNEL_NAMES, N_CHANNELS


def test_claim_nothing_is_204(client, engine_headers, engine_id):
    r = client.post("/api/v1/engine/claim", headers=engine_headers, json={"engine_id": engine_id})
    assert r.status_code == 204


def test_claim_returns_spec_and_record(client, operator, engine_headers, engine_id):
    rid = queue(client, operator, scale=0.5)[0]
    r = client.post("/api/v1/engine/claim", headers=engine_headers, json={"engine_id": engine_id})
    assert r.status_code == 200
    body = r.json()
    assert body["run_id"] == rid and body["spec"]["scale"] == 0.5
    rec = body["record"]
    assert rec["name"] == "elcentro" and rec["dt"] == 0.01 and len(rec["accel_g"]) == 4000
    assert abs(max(abs(x) for x in rec["accel_g"]) - 0.3129) < 5e-4    # unscaled, g
    run = client.get(f"/api/v1/runs/{rid}", headers=operator).json()
    assert run["state"] == "running" and run["engine_id"] == engine_id


def test_retried_claim_with_the_same_key_gets_the_same_run(client, operator, engine_headers, engine_id):
    """A claim whose answer never reached the engine (timed out) is retried with the same key and
    hands out the same run again instead of orphaning it; a new key claims the next run."""
    first, second = queue(client, operator)[0], queue(client, operator)[0]

    def claim(key=None):
        body = {"engine_id": engine_id} | ({"claim_key": key} if key else {})
        return client.post("/api/v1/engine/claim", headers=engine_headers, json=body)

    assert claim("k" * 16).json()["run_id"] == first
    again = claim("k" * 16)
    assert again.status_code == 200 and again.json()["run_id"] == first
    assert again.json()["record"]["name"] == "elcentro"
    assert claim("n" * 16).json()["run_id"] == second     # a new key: the next queued run
    assert claim("z" * 16).status_code == 204
    assert claim("bad key!").status_code == 422           # keys are checked


def test_claim_only_for_the_engines_rigs(client, admin, operator, engine_id):
    queue(client, operator, rig="shake-table", mode="realtime")
    tok = client.post("/api/v1/engines/tokens", headers=admin, json={"name": "other"}).json()["token"]
    h = {"Authorization": f"Bearer {tok}"}
    other = client.post("/api/v1/engine/register", headers=h, json={
        "name": "sim-only", "rigs": [{"name": "virtual", "kind": "virtual"}]}).json()["engine_id"]
    assert client.post("/api/v1/engine/claim", headers=h, json={"engine_id": other}).status_code == 204
    # another token's engine id is refused
    r = client.post("/api/v1/engine/claim", headers=h, json={"engine_id": engine_id})
    assert r.status_code == 403


def test_start_checks_channels(client, operator, engine_headers, engine_id):
    queue(client, operator)
    rid = client.post("/api/v1/engine/claim", headers=engine_headers,
                      json={"engine_id": engine_id}).json()["run_id"]
    r = client.post(f"/api/v1/engine/runs/{rid}/start", headers=engine_headers,
                    json={"snapshot": {}, "n_steps": 10, "channels": ["t", "x1"]})
    assert r.status_code == 422 and r.json()["errors"][0]["loc"] == ["body", "channels"]


def test_samples_idempotent_and_overlap_safe(client, app, operator, engine_headers, engine_id):
    queue(client, operator)
    rid = run_to_running(client, engine_headers, engine_id)
    assert send(client, engine_headers, rid, 0, 40)["stored_until"] == 40
    assert send(client, engine_headers, rid, 0, 40)["stored_until"] == 40      # resent
    assert send(client, engine_headers, rid, 80, 40)["stored_until"] == 40     # gap: 40..80 missing
    assert send(client, engine_headers, rid, 20, 60)["stored_until"] == 120    # overlap fills the gap
    text = client.get(f"/api/v1/runs/{rid}/signals.csv", headers=operator).text
    lines = text.strip().split("\n")
    assert lines[0].startswith("t [s],ag [m/s^2],x1 [m]")
    data = np.array([[float(x) for x in ln.split(",")] for ln in lines[1:]])
    np.testing.assert_allclose(data, rows(0, 120), rtol=1e-14, atol=0)   # 15 significant digits


def test_samples_bad_body_is_422(client, operator, engine_headers, engine_id):
    queue(client, operator)
    rid = run_to_running(client, engine_headers, engine_id)
    r = client.post(f"/api/v1/engine/runs/{rid}/samples?start=0",
                    headers={**engine_headers, "Content-Type": "application/octet-stream"}, content=b"x" * 13)
    assert r.status_code == 422 and "float64" in r.json()["detail"]
    r = client.post(f"/api/v1/engine/runs/{rid}/samples", headers=engine_headers, content=b"")
    assert r.status_code == 422 and r.json()["errors"][0]["loc"] == ["query", "start"]


def test_finish_stores_indices_and_409_after(client, operator, engine_headers, engine_id):
    queue(client, operator)
    rid = run_to_running(client, engine_headers, engine_id)
    send(client, engine_headers, rid, 0, 101)
    ind = {"J1": 0.8, "J2": 0.7, "J3": 1.2, "J4": 2.0, "J5": 0.01, "J6": 300.0}
    fin = {"state": "completed", "reason": None, "trip_step": None, "n_samples": 101, "indices": ind,
           "telemetry": {"deadline_misses": 0}}
    assert client.post(f"/api/v1/engine/runs/{rid}/finish", headers=engine_headers,
                       json=fin).status_code == 200
    assert client.post(f"/api/v1/engine/runs/{rid}/finish", headers=engine_headers,
                       json=fin).status_code == 409
    got = client.get(f"/api/v1/runs/{rid}/indices", headers=operator).json()
    assert got["state"] == "completed" and got["indices"]["J6"] == 300.0
    run = client.get(f"/api/v1/runs/{rid}", headers=operator).json()
    assert run["telemetry"] == {"deadline_misses": 0} and run["progress"] == 1.0 and run["reason"] is None
    assert run["step"] == 100   # steps done = samples - 1, even with no heartbeat in between
    csv = client.get(f"/api/v1/runs/indices.csv?ids={rid}", headers=operator).text.splitlines()
    assert csv[0].startswith("run_id,record,scale,controller,state,J1 [-]") and "J6 [N]" in csv[0]
    assert csv[1].split(",")[:5] == [str(rid), "elcentro", "0.4", "clipped-qft", "completed"]
    assert csv[1].split(",")[10] == "300.0"
    # the engine is told a final run is over
    hb = client.post("/api/v1/engine/heartbeat", headers=engine_headers,
                     json={"engine_id": engine_id, "run_id": rid}).json()
    assert hb["abort"] is True


def test_finish_with_missing_samples_says_so(client, operator, engine_headers, engine_id):
    queue(client, operator)
    rid = run_to_running(client, engine_headers, engine_id)
    send(client, engine_headers, rid, 0, 50)
    fin = {"state": "completed", "n_samples": 101}
    assert client.post(f"/api/v1/engine/runs/{rid}/finish", headers=engine_headers,
                       json=fin).status_code == 200
    assert "50 of 101" in client.get(f"/api/v1/runs/{rid}", headers=operator).json()["reason"]


def test_indices_csv_bad_ids(client, viewer):
    r = client.get("/api/v1/runs/indices.csv?ids=1,x", headers=viewer)
    assert r.status_code == 422 and r.json()["errors"][0]["loc"] == ["query", "ids"]
    assert client.get("/api/v1/runs/indices.csv?ids=12345", headers=viewer).status_code == 404


def test_csv_channels_and_decimate(client, operator, engine_headers, engine_id):
    queue(client, operator)
    rid = run_to_running(client, engine_headers, engine_id)
    send(client, engine_headers, rid, 0, 40)
    send(client, engine_headers, rid, 40, 40)
    lines = client.get(f"/api/v1/runs/{rid}/signals.csv?channels=t,x1&decimate=3",
                       headers=operator).text.strip().split("\n")
    assert lines[0] == "t [s],x1 [m]"
    data = np.array([[float(x) for x in ln.split(",")] for ln in lines[1:]])
    np.testing.assert_allclose(data, rows(0, 80)[::3][:, [0, 2]], rtol=1e-14, atol=0)
    bad = client.get(f"/api/v1/runs/{rid}/signals.csv?channels=t,warp", headers=operator)
    assert bad.status_code == 422 and "warp" in bad.json()["detail"]
    js = client.get(f"/api/v1/runs/{rid}/signals?channels=x1&max_points=20", headers=operator).json()
    assert js["decimation"] == 4 and js["channels"] == ["x1"] and len(js["data"]) == 20
    assert js["data"][1][0] == rows(4, 1)[0, 2]


def test_heartbeat_loss_marks_failed_keeping_samples(client, app, operator, engine_headers, engine_id):
    queue(client, operator)
    rid = run_to_running(client, engine_headers, engine_id)
    send(client, engine_headers, rid, 0, 40)
    app.state.watchdog.timeout = 0.3     # the background task (every 0.5 s) does the rest
    import time

    t0 = time.monotonic()
    while client.get(f"/api/v1/runs/{rid}", headers=operator).json()["state"] == "running":
        assert time.monotonic() - t0 < 20, "the watchdog never failed the silent run"
        time.sleep(0.1)
    assert time.monotonic() - t0 >= 0.3
    run = client.get(f"/api/v1/runs/{rid}", headers=operator).json()
    assert run["state"] == "failed" and run["reason"] == "engine heartbeat lost" and run["stored_until"] == 40
    # never re-queued; the engine, if it comes back, is told to stop
    assert client.post("/api/v1/engine/claim", headers=engine_headers,
                       json={"engine_id": engine_id}).status_code == 204
    assert send(client, engine_headers, rid, 40, 40)["abort"] is True
    assert len(client.get(f"/api/v1/runs/{rid}/signals.csv", headers=operator).text.strip().split("\n")) == 81


def test_engines_listed_with_state_and_rigs(client, viewer, engine_id):
    r = client.get("/api/v1/engines", headers=viewer).json()
    eng = next(e for e in r["data"] if e["id"] == engine_id)
    assert eng["state"] == "online" and {x["name"] for x in eng["rigs"]} == {"virtual", "shake-table"}
    assert len(CHANNEL_NAMES) == N_CHANNELS


def _finish(client, engine_headers, rid, **body):
    return client.post(f"/api/v1/engine/runs/{rid}/finish", headers=engine_headers,
                       json={"n_samples": 0, **body})


def test_finish_records_the_fail_cause(client, operator, engine_headers, engine_id):
    """A failed run says why, for code (``fail_cause``), next to the reason for people; an engine
    that does not say is an engine error; only a failed run has a cause."""
    got = {}
    for body in ({"state": "failed", "reason": "refused: stroke", "fail_cause": "engine_refused"},
                 {"state": "failed", "reason": "loop process died (signal 9)", "fail_cause": "loop_died"},
                 {"state": "failed", "reason": "RuntimeError: x"},
                 {"state": "completed"}):
        queue(client, operator)
        rid = run_to_running(client, engine_headers, engine_id)
        assert _finish(client, engine_headers, rid, **body).status_code == 200
        got[rid] = client.get(f"/api/v1/runs/{rid}", headers=operator).json()["fail_cause"]
    assert list(got.values()) == ["engine_refused", "loop_died", "engine_error", None]
    listed = client.get("/api/v1/runs", headers=operator).json()["data"]
    assert {r["id"]: r["fail_cause"] for r in listed} == got
    queue(client, operator)
    rid = run_to_running(client, engine_headers, engine_id)
    r = _finish(client, engine_headers, rid, state="completed", fail_cause="engine_error")
    assert r.status_code == 422 and r.json()["errors"][0]["loc"] == ["body", "fail_cause"]
    r = _finish(client, engine_headers, rid, state="failed", fail_cause="engine_lost")   # the backend's own
    assert r.status_code == 422 and r.json()["errors"][0]["loc"] == ["body", "fail_cause"]
    assert client.get(f"/api/v1/runs/{rid}", headers=operator).json()["state"] == "running"
