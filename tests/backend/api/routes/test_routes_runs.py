"""Runs: list with filters and pagination, cancel/abort/reorder state rules (409), 404s."""

from __future__ import annotations

from bt_utils import queue, run_to_running


def test_list_filters_and_pagination(client, operator):
    queue(client, operator, controller="passive-on")
    queue(client, operator, controller="passive-off", record="northridge")
    for _ in range(3):
        queue(client, operator)
    r = client.get("/api/v1/runs?limit=2", headers=operator).json()
    assert r["count"] == 5 and len(r["data"]) == 2 and r["data"][0]["id"] > r["data"][1]["id"]
    page2 = client.get("/api/v1/runs?limit=2&skip=2", headers=operator).json()["data"]
    assert not {x["id"] for x in r["data"]} & {x["id"] for x in page2}
    assert client.get("/api/v1/runs?controller=passive-on", headers=operator).json()["count"] == 1
    assert client.get("/api/v1/runs?record=northridge", headers=operator).json()["count"] == 1
    assert client.get("/api/v1/runs?state=queued,running", headers=operator).json()["count"] == 5
    assert client.get("/api/v1/runs?state=completed", headers=operator).json()["count"] == 0
    bad = client.get("/api/v1/runs?state=sleeping", headers=operator)
    assert bad.status_code == 422 and bad.json()["errors"][0]["loc"] == ["query", "state"]
    assert client.get("/api/v1/runs?limit=0", headers=operator).status_code == 422


def test_unknown_run_is_404(client, viewer, operator):
    for path in ("/api/v1/runs/999", "/api/v1/runs/999/indices", "/api/v1/runs/999/signals.csv"):
        assert client.get(path, headers=viewer).status_code == 404, path
    assert client.post("/api/v1/runs/999/cancel", headers=operator).status_code == 404


def test_cancel_queued_then_409(client, operator):
    rid = queue(client, operator)[0]
    r = client.post(f"/api/v1/runs/{rid}/cancel", headers=operator)
    assert r.status_code == 200 and r.json()["state"] == "cancelled"
    r = client.post(f"/api/v1/runs/{rid}/cancel", headers=operator)
    assert r.status_code == 409 and "cancelled" in r.json()["detail"]


def test_abort_needs_running(client, operator, engine_headers, engine_id):
    rid = queue(client, operator)[0]
    r = client.post(f"/api/v1/runs/{rid}/abort", headers=operator)
    assert r.status_code == 409 and "cancel" in r.json()["detail"]
    assert run_to_running(client, engine_headers, engine_id) == rid
    r = client.post(f"/api/v1/runs/{rid}/abort", headers=operator, json={"reason": "smoke"})
    assert r.status_code == 200 and r.json()["abort_requested"] is True
    hb = client.post("/api/v1/engine/heartbeat", headers=engine_headers,
                     json={"engine_id": engine_id, "run_id": rid, "progress": 0.1, "step": 10}).json()
    assert hb["abort"] is True and "smoke" in hb["reason"]
    assert client.post(f"/api/v1/runs/{rid}/cancel", headers=operator).status_code == 409


def test_reorder_changes_claim_order(client, operator, engine_headers, engine_id):
    a, b, c = (queue(client, operator)[0] for _ in range(3))
    r = client.post(f"/api/v1/runs/{c}/reorder", headers=operator, json={"priority": 5})
    assert r.status_code == 200 and r.json()["priority"] == 5
    order = client.get("/api/v1/runs?order=queue", headers=operator).json()["data"]
    assert [x["id"] for x in order] == [c, a, b]
    got = [client.post("/api/v1/engine/claim", headers=engine_headers,
                       json={"engine_id": engine_id}).json()["run_id"]
           for _ in range(3)]
    assert got == [c, a, b]
    assert client.post(f"/api/v1/runs/{a}/reorder", headers=operator, json={"priority": 1}).status_code == 409
    assert client.post(f"/api/v1/runs/{a}/reorder", headers=operator,
                       json={"priority": 10**6}).status_code == 422


def test_signals_of_a_run_with_non_finite_rows_are_null_not_500(client, operator, engine_headers,
                                                                engine_id):
    """Issue 11: a run that diverged holds NaN/inf rows; GET /signals answered 500 (JSON has no
    NaN). Now non-finite values are null, finite ones exact; the CSV writes them as nan/inf."""
    import numpy as np
    from bt_utils import rows

    queue(client, operator)
    rid = run_to_running(client, engine_headers, engine_id)
    a = rows(0, 20)
    a[5, 2], a[6, 3], a[7, 4] = np.nan, np.inf, -np.inf
    r = client.post(f"/api/v1/engine/runs/{rid}/samples?start=0",
                    headers={**engine_headers, "Content-Type": "application/octet-stream"},
                    content=a.astype("<f8").tobytes())
    assert r.status_code == 200
    r = client.get(f"/api/v1/runs/{rid}/signals", headers=operator)
    assert r.status_code == 200, r.text
    data = r.json()["data"]
    assert len(data) == 20 and data[5][2] is None and data[6][3] is None and data[7][4] is None
    assert data[4] == a[4].tolist() and data[5][1] == a[5, 1]
    r = client.get(f"/api/v1/runs/{rid}/signals", headers=operator, params={"channels": "t,x1"})
    assert r.status_code == 200 and len(r.json()["data"][0]) == 2
    lines = client.get(f"/api/v1/runs/{rid}/signals.csv", headers=operator).text.splitlines()
    assert len(lines) == 21 and "nan" in lines[6] and "inf" in lines[7]
