"""The e-stop's push before any database read (backend/estop_fast.py): which tokens it trusts from
memory, for how long, and that a revocation, a role change or a deactivation in this process ends
that trust at once; which runs it knows to be running."""

from __future__ import annotations

import time

from bt_utils import queue, run_to_running
from sqlalchemy import text

from backend.api.routes import queue as queue_route
from backend.estop_fast import OperatorTokens, RunningRuns


def test_operator_tokens_expire_and_are_bounded():
    t = OperatorTokens(ttl_s=0.2)
    t.remember("tok-a", "user:a", 1, None)
    t.remember("tok-b", "user:b", 2, 0.05)           # the token itself expires sooner
    t.remember("tok-c", "user:c", 3, -1.0)           # already expired: never kept
    assert t.lookup("tok-a") == ("user:a", 1) and t.lookup("tok-b") == ("user:b", 2)
    assert t.lookup("tok-c") is None and t.lookup(None) is None and t.lookup("other") is None
    time.sleep(0.1)
    assert t.lookup("tok-b") is None and t.lookup("tok-a") == ("user:a", 1)
    time.sleep(0.15)
    assert t.lookup("tok-a") is None and len(t) == 0


def test_running_runs_follow_claims_and_finishes():
    r = RunningRuns()
    r.running(7, 100)
    r.running(8, 101)
    r.running(None, 102)        # a run without an engine is not tracked
    assert sorted(r.pairs()) == [(100, 7), (101, 8)]
    r.ended(7, 99)              # an older run's finish leaves the current one
    r.ended(8, 101)
    assert r.pairs() == [(100, 7)]


def _estop(client, headers):
    return client.post("/api/v1/queue/estop", headers=headers, json={"reason": "test"})


def _arm(client, headers):
    assert client.post("/api/v1/queue/arm", headers=headers, json={"reason": "ok"}).status_code == 200


def test_only_operator_tokens_verified_by_this_process_are_remembered(app, client, operator, viewer, admin):
    tokens = app.state.operator_tokens
    assert tokens.lookup(viewer["Authorization"].split()[1]) is None
    client.get("/api/v1/queue", headers=viewer)
    client.get("/api/v1/queue", headers=operator)
    assert tokens.lookup(viewer["Authorization"].split()[1]) is None           # a viewer may not e-stop
    assert tokens.lookup(operator["Authorization"].split()[1])[0].startswith("user:operator-")
    assert _estop(client, viewer).status_code == 403


def test_a_revoked_token_stops_at_once_in_this_process(app, client, operator, admin):
    tok = operator["Authorization"].split()[1]
    assert _estop(client, operator).status_code == 200
    _arm(client, operator)
    assert app.state.operator_tokens.lookup(tok) is not None
    assert client.post("/api/v1/auth/logout", headers=operator).status_code == 204   # revokes it
    assert app.state.operator_tokens.lookup(tok) is None
    assert _estop(client, operator).status_code == 401
    assert client.get("/api/v1/queue", headers=admin).json()["state"] == "armed"


def test_a_new_sign_in_keeps_the_others_trusted(app, client, operator, make_user):
    tok = operator["Authorization"].split()[1]
    client.get("/api/v1/queue", headers=operator)
    make_user("operator")                                        # a user created, a sign-in
    assert app.state.operator_tokens.lookup(tok) is not None


def test_a_role_change_or_deactivation_ends_the_trust(app, client, admin, make_user):
    for change in ({"role": "viewer"}, {"is_active": False}):
        h = make_user("operator")
        client.get("/api/v1/queue", headers=h)
        me = client.get("/api/v1/auth/me", headers=h).json()
        assert app.state.operator_tokens.lookup(h["Authorization"].split()[1]) is not None
        r = client.patch(f"/api/v1/users/{me['id']}", headers=admin, json=change)
        assert r.status_code == 200, r.text
        assert _estop(client, h).status_code in (401, 403), change


def test_another_process_revocation_is_honoured_within_the_ttl(app, client, operator, admin):
    """A write this process did not make (another backend process, a DBA) is not seen by the
    flush hook: the token is trusted for at most ``ttl_s`` more, then the database decides."""
    app.state.operator_tokens.ttl_s = 0.3
    tok = operator["Authorization"].split()[1]
    client.get("/api/v1/queue", headers=operator)
    with app.state.engine.begin() as c:
        c.execute(text("UPDATE api_tokens SET revoked = :t"), {"t": True})
    assert app.state.operator_tokens.lookup(tok) is not None
    assert _estop(client, operator).status_code == 200          # within the window: the safe side
    time.sleep(0.35)
    assert _estop(client, operator).status_code == 401


def test_the_estop_from_memory_tells_the_running_engine_and_holds(app, client, operator, engine_headers,
                                                                   engine_id, monkeypatch):
    queue(client, operator)
    rid = run_to_running(client, engine_headers, engine_id)
    assert app.state.running.pairs() == [(rid, engine_id)]
    client.get("/api/v1/queue", headers=operator)               # the operator's token is now known
    def no_read(*a):
        raise AssertionError("the e-stop read the token before telling the engine")

    monkeypatch.setattr(queue_route, "principal_of", no_read)
    pushed = []
    app.state.commands.push_estop = lambda eid, run_id, why, route_ns=None: pushed.append((eid, run_id))
    r = _estop(client, operator)
    assert r.status_code == 200 and r.json()["aborted_runs"] == [rid] and r.json()["state"] == "held"
    assert pushed == [(engine_id, rid)]                          # once: from memory, not again late
    monkeypatch.undo()
    h2 = {"Authorization": "Bearer not-a-token"}
    assert _estop(client, h2).status_code == 401                 # unknown: the database decides
