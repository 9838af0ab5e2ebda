"""The lab queue (armed / paused / held): an e-stop aborts every running run in one call and no
run is claimed until an operator re-arms with a reason; the state survives a restart; every
change is audited. The two-person rule for hardware runs on a rig that asks for it."""

from __future__ import annotations

from bt_utils import queue, run_to_running, send
from fastapi.testclient import TestClient

from backend.main import create_app


def _claim(client, eng_h, engine_id):
    return client.post("/api/v1/engine/claim", headers=eng_h, json={"engine_id": engine_id})


def _audit(client, admin, action):
    return [a for a in client.get("/api/v1/audit", headers=admin, params={"action": action}).json()["data"]]


def test_a_fresh_lab_is_armed_and_anyone_signed_in_reads_it(client, viewer):
    r = client.get("/api/v1/queue", headers=viewer)
    assert r.status_code == 200
    body = r.json()
    assert set(body) == {"state", "since", "by", "reason"} and body["state"] == "armed"
    assert client.get("/api/v1/queue").status_code == 401


def test_estop_aborts_every_running_run_and_nothing_is_claimed_until_armed(client, admin, operator,
                                                                           engine_headers, engine_id):
    ids = queue(client, operator) + queue(client, operator) + queue(client, operator)
    first = run_to_running(client, engine_headers, engine_id)
    assert first == ids[0]
    r = client.post("/api/v1/queue/estop", headers=operator)       # one call, no body, no confirmation
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["state"] == "held" and body["aborted_runs"] == [first] and body["by"].startswith("user:")
    # the engine hears it in the reply to its next samples POST (the fallback path)...
    ans = send(client, engine_headers, first, 0, 40)
    assert ans["abort"] is True and "e-stop" in ans["reason"] and ans["stored_until"] == 40   # rows kept
    # ...and nothing else is claimed while held
    for _ in range(3):
        assert _claim(client, engine_headers, engine_id).status_code == 204
    runs = client.get("/api/v1/runs", headers=operator, params={"state": "queued"}).json()
    assert runs["count"] == 2
    assert client.get("/api/v1/queue", headers=operator).json()["state"] == "held"
    # arming needs a reason, and it must name it
    for bad in (None, {}, {"reason": "   "}):
        r = client.post("/api/v1/queue/arm", headers=operator, **({} if bad is None else {"json": bad}))
        assert r.status_code == 422, (bad, r.text)
        assert r.json()["errors"][0]["loc"] == ["body", "reason"], r.json()
    r = client.post("/api/v1/queue/arm", headers=operator, json={"reason": "checked the actuator"})
    assert r.status_code == 200 and r.json()["state"] == "armed"
    assert r.json()["reason"] == "checked the actuator"
    got = _claim(client, engine_headers, engine_id)
    assert got.status_code == 200 and got.json()["run_id"] == ids[1]
    assert [a["detail"]["aborted_runs"] for a in _audit(client, admin, "queue.estop")] == [[first]]
    assert _audit(client, admin, "queue.arm")[0]["detail"] == {"reason": "checked the actuator",
                                                               "before": "held"}
    assert any(a["target"] == f"run:{first}" for a in _audit(client, admin, "run.abort"))


def test_pause_lets_the_running_run_finish_and_starts_nothing(client, admin, operator, engine_headers,
                                                              engine_id):
    ids = queue(client, operator) + queue(client, operator)
    first = run_to_running(client, engine_headers, engine_id)
    r = client.post("/api/v1/queue/pause", headers=operator)
    assert r.status_code == 200 and r.json()["state"] == "paused"
    ans = send(client, engine_headers, first, 0, 40)
    assert ans["abort"] is False                                # the running run goes on
    assert _claim(client, engine_headers, engine_id).status_code == 204
    r = client.post(f"/api/v1/engine/runs/{first}/finish", headers=engine_headers,
                    json={"state": "completed", "n_samples": 40})
    assert r.status_code == 200 and client.get(f"/api/v1/runs/{first}", headers=operator).json()["state"] == \
        "completed"
    assert _claim(client, engine_headers, engine_id).status_code == 204
    assert client.post("/api/v1/queue/arm", headers=operator, json={"reason": "go"}).status_code == 200
    assert _claim(client, engine_headers, engine_id).json()["run_id"] == ids[1]
    assert _audit(client, admin, "queue.pause")[0]["detail"]["before"] == "armed"


def test_held_is_left_only_by_arming(client, operator):
    assert client.post("/api/v1/queue/estop", headers=operator, json={"reason": "smoke"}).status_code == 200
    r = client.post("/api/v1/queue/pause", headers=operator)
    assert r.status_code == 409 and "arm" in r.json()["detail"]
    q = client.get("/api/v1/queue", headers=operator).json()
    assert q["state"] == "held" and q["reason"] == "smoke"


def test_who_may_change_the_queue(client, viewer, operator, admin):
    for path, body in (("estop", None), ("pause", None), ("arm", {"reason": "x"})):
        assert client.post(f"/api/v1/queue/{path}", headers=viewer, json=body).status_code == 403, path
    assert client.post("/api/v1/queue/estop", headers=admin).status_code == 200
    assert client.post("/api/v1/queue/arm", headers=admin, json={"reason": "x"}).status_code == 200
    r = client.post("/api/v1/queue/estop", headers=operator, json={"reason": "r" * 301})
    assert r.status_code == 422 and r.json()["errors"][0]["loc"] == ["body", "reason"]
    r = client.post("/api/v1/queue/estop", headers=operator, json={"why": "typo"})
    assert r.status_code == 422


def test_the_state_survives_a_backend_restart(db, client, operator):
    assert client.post("/api/v1/queue/estop", headers=operator, json={"reason": "leak"}).status_code == 200
    settings, engine = db
    again = create_app(settings, engine, announce=lambda m: None)   # a new process on the same database
    with TestClient(again) as c2:
        q = c2.get("/api/v1/queue", headers=operator).json()
    assert q["state"] == "held" and q["reason"] == "leak"


def test_two_person_rule_for_hardware_runs(client, admin, operator, make_user, engine_headers, engine_id):
    """A rig with two_person set: its hardware runs are claimed only after an operator other than
    the submitter approved them; other rigs and virtual runs are not held back."""
    r = client.put("/api/v1/rigs/shake-table/settings", headers=operator, json={"two_person": True})
    assert r.status_code == 403                                   # admins set rig settings
    r = client.put("/api/v1/rigs/shake-table/settings", headers=admin, json={"two_person": True})
    assert r.status_code == 200 and r.json()["two_person"] is True
    rigs = {x["name"]: x for x in client.get("/api/v1/rigs", headers=operator).json()["data"]}
    assert rigs["shake-table"]["two_person"] is True and rigs["virtual"]["two_person"] is False
    hw = queue(client, operator, rig="shake-table", mode="realtime", duration=0.5)[0]
    assert _claim(client, engine_headers, engine_id).status_code == 204        # not approved yet
    virt = queue(client, operator)[0]
    assert _claim(client, engine_headers, engine_id).json()["run_id"] == virt   # others go past it
    r = client.post(f"/api/v1/runs/{hw}/approve", headers=operator)             # the submitter
    assert r.status_code == 403 and "second operator" in r.json()["detail"]
    second = make_user("operator")
    r = client.post(f"/api/v1/runs/{hw}/approve", headers=second)
    assert r.status_code == 200 and r.json()["approved_by"] is not None and r.json()["approved_at"]
    assert client.post(f"/api/v1/runs/{hw}/approve", headers=second).status_code == 409   # once
    assert client.post(f"/api/v1/runs/{hw}/approve", headers=make_user("viewer")).status_code == 403
    assert _claim(client, engine_headers, engine_id).json()["run_id"] == hw
    assert client.post(f"/api/v1/runs/{hw}/approve", headers=admin).status_code == 409    # running now
    assert _audit(client, admin, "run.approve")[0]["target"] == f"run:{hw}"
    assert _audit(client, admin, "rig.settings.set")[0]["detail"] == {"two_person": True}
    # switched off: an unapproved hardware run is claimed again
    client.put("/api/v1/rigs/shake-table/settings", headers=admin, json={"two_person": False})
    hw2 = queue(client, operator, rig="shake-table", mode="realtime", duration=0.5)[0]
    assert _claim(client, engine_headers, engine_id).json()["run_id"] == hw2


def test_bad_rig_settings_are_422(client, admin):
    for body in ({}, {"two_person": "maybe"}, {"two_person": True, "extra": 1}):
        r = client.put("/api/v1/rigs/virtual/settings", headers=admin, json=body)
        assert r.status_code == 422, body


STUDY = {"name": "held?", "base": {"record": "elcentro", "duration": 2.0},
         "grid": [{"param": "controller", "values": ["passive-on", "clipped-qft"]}]}


def test_the_study_runner_claims_nothing_while_paused_or_held(client, operator, engine_headers):
    """The study runner claims through the engine API too: the queue's hold stops it as well
    (no study starts, resumes or is taken over until the queue is armed)."""
    r = client.post("/api/v1/studies", headers=operator, json=STUDY)
    assert r.status_code == 201, r.text
    sid = r.json()["id"]

    def claim(runner="r1"):
        return client.post("/api/v1/engine/studies/claim", headers=engine_headers, json={"runner": runner})

    assert client.post("/api/v1/queue/estop", headers=operator).status_code == 200
    assert claim().status_code == 204
    assert client.post("/api/v1/queue/arm", headers=operator, json={"reason": "ok"}).status_code == 200
    assert client.post("/api/v1/queue/pause", headers=operator).status_code == 200
    assert claim().status_code == 204
    assert client.get(f"/api/v1/studies/{sid}", headers=operator).json()["state"] == "queued"
    assert client.post("/api/v1/queue/arm", headers=operator, json={"reason": "go"}).status_code == 200
    got = claim()
    assert got.status_code == 200 and got.json()["study_id"] == sid
    # held again: the runner that holds it, restarted, does not resume it until armed
    assert client.post("/api/v1/queue/estop", headers=operator).status_code == 200
    assert claim().status_code == 204
