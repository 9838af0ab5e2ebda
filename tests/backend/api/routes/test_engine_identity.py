"""Issue 11, finding 1: an engine token is bound to one engine identity. Another admin-issued
engine token cannot take over a running engine (register under its name), nor post rows,
heartbeats, start or finish into the runs that engine claimed; the operator's e-stop reaches the
real engine. A token an admin issues *for* an engine name (rotation) replaces the old one."""

from __future__ import annotations

import json

from bt_utils import auth, queue, rows, run_to_running, send

from rt_engine.core.channels import CHANNEL_NAMES

RIGS = [{"name": "virtual", "kind": "virtual", "hardware": False, "limits": {}}]
FIN = {"state": "completed", "reason": None, "trip_step": None, "n_samples": 40, "indices": {"J1": 1.0},
       "telemetry": {}}


def _token(client, admin, name="engine", engine_name=None) -> dict:
    body = {"name": name} | ({"engine_name": engine_name} if engine_name else {})
    r = client.post("/api/v1/engines/tokens", headers=admin, json=body)
    assert r.status_code == 201, r.text
    return auth(r.json()["token"])


def _register(client, h, name):
    return client.post("/api/v1/engine/register", headers=h, json={"name": name, "rigs": RIGS})


def _post_rows(client, h, rid, start, n, **params):
    return client.post(f"/api/v1/engine/runs/{rid}/samples", params={"start": start, **params},
                       headers={**h, "Content-Type": "application/octet-stream"},
                       content=rows(start, n).astype("<f8").tobytes())


def test_another_token_cannot_take_over_a_running_engine(client, admin, operator):
    real = _token(client, admin, "lab pc")
    r = _register(client, real, "local-engine")
    assert r.status_code == 200, r.text
    real_id = r.json()["engine_id"]
    queue(client, operator)
    rid = run_to_running(client, real, real_id)
    assert send(client, real, rid, 0, 40)["stored_until"] == 40

    intruder = _token(client, admin, "intruder")
    # 1. registering under the running engine's name is refused, the engine stays the real one's
    r = _register(client, intruder, "local-engine")
    assert r.status_code == 403, r.text
    assert "local-engine" in r.json()["detail"] and "bound" in r.json()["detail"]
    engines = client.get("/api/v1/engines", headers=operator).json()["data"]
    assert [(e["id"], e["name"]) for e in engines] == [(real_id, "local-engine")]
    # 2. the intruder's own engine gets nothing of the real engine's run
    own = _register(client, intruder, "intruder-engine")
    assert own.status_code == 200
    own_id = own.json()["engine_id"]
    for params in ({}, {"engine_id": own_id}, {"engine_id": real_id}):
        r = _post_rows(client, intruder, rid, 40, 40, **params)
        assert r.status_code == 403, (params, r.text)
    for body in ({"engine_id": own_id, "run_id": rid}, {"engine_id": real_id, "run_id": rid},
                 {"engine_id": real_id}):
        r = client.post("/api/v1/engine/heartbeat", headers=intruder, json=body)
        assert r.status_code == 403, (body, r.text)
    r = client.post("/api/v1/engine/claim", headers=intruder, json={"engine_id": real_id})
    assert r.status_code == 403
    r = client.post(f"/api/v1/engine/runs/{rid}/start", headers=intruder,
                    json={"snapshot": {}, "n_steps": 1, "channels": list(CHANNEL_NAMES)})
    assert r.status_code == 403
    # 3. a forged finish is refused: the run is still running, nothing forged was stored
    r = client.post(f"/api/v1/engine/runs/{rid}/finish", headers=intruder, json=FIN)
    assert r.status_code == 403
    run = client.get(f"/api/v1/runs/{rid}", headers=operator).json()
    assert run["state"] == "running" and run["stored_until"] == 40 and run["engine_id"] == real_id
    # 4. the operator's e-stop reaches the real engine (in its next heartbeat and samples answers)
    assert client.post(f"/api/v1/runs/{rid}/abort", headers=operator, json={}).status_code == 200
    hb = client.post("/api/v1/engine/heartbeat", headers=real, json={"engine_id": real_id, "run_id": rid})
    assert hb.status_code == 200 and hb.json()["abort"] is True
    assert send(client, real, rid, 40, 40)["abort"] is True
    r = client.post(f"/api/v1/engine/runs/{rid}/finish", headers=real,
                    json={**FIN, "state": "aborted", "n_samples": 80})
    assert r.status_code == 200
    assert client.get(f"/api/v1/runs/{rid}", headers=operator).json()["state"] == "aborted"
    # refusals are in the audit log
    audit = client.get("/api/v1/audit", headers=admin, params={"action": "engine.register.refused"}).json()
    assert audit["count"] >= 1


def test_a_token_is_bound_to_one_engine(client, admin):
    h = _token(client, admin)
    assert _register(client, h, "first").status_code == 200
    assert _register(client, h, "first").status_code == 200         # its own engine again: fine
    r = _register(client, h, "second")
    assert r.status_code == 403 and "first" in r.json()["detail"]
    # a token issued for an engine name registers only under that name
    named = _token(client, admin, engine_name="rig-pc")
    r = _register(client, named, "other-name")
    assert r.status_code == 403 and "rig-pc" in r.json()["detail"]
    assert _register(client, named, "rig-pc").status_code == 200


def test_a_token_issued_for_the_engine_replaces_the_old_one(client, admin, operator):
    old = _token(client, admin)
    eng_id = _register(client, old, "lab-pc").json()["engine_id"]
    queue(client, operator)
    rid = run_to_running(client, old, eng_id)
    new = _token(client, admin, "rotated", engine_name="lab-pc")
    r = _register(client, new, "lab-pc")
    assert r.status_code == 200 and r.json()["engine_id"] == eng_id   # the same engine, new token
    # the replaced token is revoked: it reaches nothing any more
    assert _register(client, old, "lab-pc").status_code == 401
    assert _post_rows(client, old, rid, 0, 40).status_code == 401
    # the engine's run is the new token's
    assert _post_rows(client, new, rid, 0, 40).json()["stored_until"] == 40


def test_token_engine_name_is_checked(client, admin):
    r = client.post("/api/v1/engines/tokens", headers=admin, json={"name": "x", "engine_name": ""})
    assert r.status_code == 422 and r.json()["errors"][0]["loc"] == ["body", "engine_name"]


def test_serve_token_file_follows_the_engine_name(client, app, tmp_path):
    """`qftlab serve` reuses its token file for the same engine name; a revoked token is replaced
    by one issued for the engine, which takes the engine over."""
    from qftlab.commands.serve import ensure_engine_token

    path = tmp_path / "engine-token"
    sm = app.state.sessionmaker
    first = ensure_engine_token(sm, path, "local-engine")
    assert path.stat().st_mode & 0o077 == 0
    eng_id = _register(client, auth(first), "local-engine").json()["engine_id"]
    assert ensure_engine_token(sm, path, "local-engine") == first
    other = ensure_engine_token(sm, path, "renamed")            # bound elsewhere: a new token
    assert other != first and _register(client, auth(other), "renamed").status_code == 200
    with sm() as s:                                               # an admin revokes the token
        from backend.crud.users import resolve_token

        resolve_token(s, other).token.revoked = True
        s.commit()
    third = ensure_engine_token(sm, path, "local-engine")
    assert third not in (first, other)
    r = _register(client, auth(third), "local-engine")
    assert r.status_code == 200 and r.json()["engine_id"] == eng_id


def test_advertised_rig_limits_are_checked_at_registration(client, admin, operator):
    """Issue 11: an engine advertising NaN or "abc" as a hard limit was registered, and
    /experiments/check then answered ok against limits nobody enforces. Now 422 naming the rig
    and key; nothing is stored. Keys the backend does not know (a newer engine's) are kept."""
    h = _token(client, admin)
    for bad, words in (({"force_n": float("nan")}, "force_n"), ({"stroke_m": "abc"}, "stroke_m"),
                       ({"drift_m": -1}, "drift_m"), ({"voltage_min": 6.0}, "voltage_min"),
                       ({"timeout_steps": 2.5}, "timeout_steps")):
        rigs = [{"name": "virtual", "kind": "virtual"}, {"name": "bench", "kind": "network", "limits": bad}]
        r = client.post("/api/v1/engine/register", headers={**h, "Content-Type": "application/json"},
                        content=json.dumps({"name": "e", "rigs": rigs}))   # NaN as Python's json writes it
        assert r.status_code == 422, (bad, r.text)
        assert r.json()["errors"][0]["loc"][:4] == ["body", "rigs", 1, "limits"]
        assert words in r.json()["detail"]
    assert client.get("/api/v1/engines", headers=operator).json()["count"] == 0
    ok = [{"name": "bench", "kind": "network", "limits": {"force_n": 800, "warp": 1}}]
    r = client.post("/api/v1/engine/register", headers=h, json={"name": "e", "rigs": ok})
    assert r.status_code == 200
