"""Login, tokens, roles: every mutating route refuses anonymous and viewer callers (enumerated
from the app, so a new route cannot slip through) and user routes refuse engine tokens."""

from __future__ import annotations

import re

from bt_utils import auth, login
from fastapi.routing import APIRoute

MUTATING = {"POST", "PUT", "PATCH", "DELETE"}
PUBLIC_MUTATIONS = {"/api/v1/auth/token"}            # login itself
VIEWER_MUTATIONS = {"/api/v1/auth/logout", "/api/v1/experiments/check"}   # own token; a check stores nothing
# any signed-in user, but never an engine token: a user's own webhooks; a design export only
# formats the controller it is given
USER_MUTATIONS = {"/api/v1/designs/export", "/api/v1/webhooks", "/api/v1/webhooks/{hook_id}",
                  "/api/v1/webhooks/{hook_id}/test"}


def _routes(app):
    """Every (method, path) the app serves under /api/v1, from its OpenAPI schema (no route of
    the API is hidden from the schema: checked below)."""
    for path, ops in app.openapi()["paths"].items():
        for m in ops:
            yield m.upper(), path


def _api_routes(router, prefix=""):
    for r in router.routes:
        if isinstance(r, APIRoute):
            yield r
        elif hasattr(r, "original_router"):   # FastAPI >= 0.16x lazily included routers
            yield from _api_routes(r.original_router)


def test_no_api_route_is_hidden_from_the_schema():
    from backend.api.main import api_router

    hidden = [r.path for r in _api_routes(api_router) if not r.include_in_schema]
    assert hidden == []
    assert len(list(_api_routes(api_router))) >= 30


def _url(path: str) -> str:
    return re.sub(r"\{[^}]+\}", "1", path)


def test_login_and_me(client):
    tok = login(client)
    r = client.get("/api/v1/auth/me", headers=auth(tok))
    assert r.status_code == 200 and r.json()["role"] == "admin"


def test_wrong_password_is_401(client):
    r = client.post("/api/v1/auth/token", data={"username": "admin", "password": "nope"})
    assert r.status_code == 401


def test_login_missing_field_is_422_naming_it(client):
    r = client.post("/api/v1/auth/token", data={"username": "admin"})
    assert r.status_code == 422
    assert r.json()["errors"][0]["loc"] == ["body", "password"] and "password" in r.json()["detail"]


def test_every_mutating_route_refuses_anonymous_and_viewer(client, app, viewer, engine_headers):
    checked = 0
    for method, path in _routes(app):
        if method not in MUTATING or path in PUBLIC_MUTATIONS:
            continue
        url = _url(path)
        r = client.request(method, url)
        assert r.status_code == 401, (method, path, r.status_code)
        if path in VIEWER_MUTATIONS:
            continue
        if path not in USER_MUTATIONS:
            r = client.request(method, url, headers=viewer, json={})
            assert r.status_code in (401, 403), (method, path, r.status_code)
        if not path.startswith("/api/v1/engine/"):
            r = client.request(method, url, headers=engine_headers, json={})
            assert r.status_code == 403, (method, path, r.status_code)
        checked += 1
    assert checked >= 15


def test_every_read_route_needs_a_token(client, app):
    for method, path in _routes(app):
        if method == "GET" and path not in {"/api/v1/health"}:
            assert client.get(_url(path)).status_code == 401, path


def test_user_token_cannot_reach_engine_api(client, admin):
    r = client.post("/api/v1/engine/register", headers=admin, json={"name": "x",
                                                                    "rigs": [{"name": "virtual"}]})
    assert r.status_code == 403


def test_operator_cannot_manage_users(client, operator):
    r = client.post("/api/v1/users", headers=operator, json={"username": "eve", "password": "12345678"})
    assert r.status_code == 403 and "admin" in r.json()["detail"]


def test_logout_revokes_the_token(client):
    h = auth(login(client))
    assert client.post("/api/v1/auth/logout", headers=h).status_code == 204
    assert client.get("/api/v1/auth/me", headers=h).status_code == 401


def test_scoped_token_is_limited(client, admin):
    me = client.get("/api/v1/auth/me", headers=admin).json()
    r = client.post(f"/api/v1/users/{me['id']}/tokens", headers=admin, json={"name": "ro",
                                                                             "scopes": ["read"]})
    assert r.status_code == 201
    ro = auth(r.json()["token"])
    assert client.get("/api/v1/runs", headers=ro).status_code == 200
    r = client.post("/api/v1/experiments", headers=ro, json={})
    assert r.status_code == 403 and "scope" in r.json()["detail"]


def test_expired_and_revoked_tokens_refused(client, admin):
    me = client.get("/api/v1/auth/me", headers=admin).json()
    r = client.post(f"/api/v1/users/{me['id']}/tokens", headers=admin, json={"name": "t"})
    tok = r.json()
    assert client.get("/api/v1/runs", headers=auth(tok["token"])).status_code == 200
    assert client.delete(f"/api/v1/tokens/{tok['id']}", headers=admin).status_code == 200
    assert client.get("/api/v1/runs", headers=auth(tok["token"])).status_code == 401


def test_tokens_stored_hashed(app, admin):
    from backend.models import ApiToken

    token = admin["Authorization"].split()[1]
    with app.state.sessionmaker() as s:
        hashes = [t.token_hash for t in s.query(ApiToken)]
    assert token not in hashes and all(len(h) == 64 for h in hashes)


def test_demoted_user_loses_rights_immediately(client, admin, make_user):
    h = make_user("operator", "dora")
    users = client.get("/api/v1/users", headers=admin).json()["data"]
    uid = next(u["id"] for u in users if u["username"] == "dora")
    assert client.patch(f"/api/v1/users/{uid}", headers=admin, json={"role": "viewer"}).status_code == 200
    assert client.post("/api/v1/experiments", headers=h, json={}).status_code == 403


def test_mutations_are_audited(client, admin, operator):
    client.post("/api/v1/experiments", headers=operator, json={"record": "elcentro"})
    r = client.get("/api/v1/audit", headers=admin).json()
    actions = {e["action"] for e in r["data"]}
    assert {"user.create", "experiment.create", "auth.login"} <= actions
    exp = next(e for e in r["data"] if e["action"] == "experiment.create")
    assert exp["actor"].startswith("user:operator") and exp["at"]


def test_login_failure_costs_the_same_for_unknown_users(client, app, monkeypatch):
    """Issue 11: user names were enumerable by timing (279 ms vs 10 ms): a known user's wrong
    password ran scrypt, an unknown user's did not. Now both hash once, with the same cost."""
    import hashlib

    calls = []
    real = hashlib.scrypt

    def counting(*a, **kw):
        calls.append(kw.get("n"))
        return real(*a, **kw)

    monkeypatch.setattr(hashlib, "scrypt", counting)
    r = client.post("/api/v1/auth/token", data={"username": "admin", "password": "wrong-one"})
    assert r.status_code == 401
    known = list(calls)
    calls.clear()
    r = client.post("/api/v1/auth/token", data={"username": "nobody-here", "password": "wrong-one"})
    unknown = list(calls)
    assert known == [app.state.settings.SCRYPT_N] and unknown == known
    assert r.status_code == 401 and r.json() == client.post(
        "/api/v1/auth/token", data={"username": "admin", "password": "x"}).json()   # same answer


def test_login_is_rate_limited_per_user_and_per_address(client, app):
    """Issue 11: repeated failures for one user (from anywhere), or from one address (for any
    user), get 429 with Retry-After -- even with the right password -- until the window passes."""
    s = app.state.settings
    for _ in range(s.LOGIN_MAX_FAILURES_PER_USER):
        r = client.post("/api/v1/auth/token", data={"username": "admin", "password": "no"})
        assert r.status_code == 401
    r = client.post("/api/v1/auth/token", data={"username": "admin", "password": "admin-pass-123"})
    assert r.status_code == 429 and int(r.headers["Retry-After"]) >= 1 and "admin" in r.json()["detail"]
    # per address: many user names from this client
    for k in range(s.LOGIN_MAX_FAILURES_PER_ADDRESS):
        r = client.post("/api/v1/auth/token", data={"username": f"guess{k}", "password": "no"})
        assert r.status_code in (401, 429)
    r = client.post("/api/v1/auth/token", data={"username": "someone-else", "password": "no"})
    assert r.status_code == 429 and "address" in r.json()["detail"]
    # the window passes (the throttle's clock is injectable)
    app.state.login_throttle.clock = lambda: 10**9
    assert client.post("/api/v1/auth/token", data={"username": "admin", "password": "admin-pass-123"}
                       ).status_code == 200
