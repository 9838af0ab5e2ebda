"""Admin account care (issue 15): password reset, the token list to revoke from, failed sign-ins
in the audit log."""

from __future__ import annotations

from bt_utils import auth, login


def _login_status(client, username, password) -> int:
    return client.post("/api/v1/auth/token", data={"username": username, "password": password}).status_code


def _uid(client, admin, username):
    users = client.get("/api/v1/users", headers=admin).json()["data"]
    return next(u["id"] for u in users if u["username"] == username)


def test_admin_resets_a_password_signs_the_user_out_and_it_is_audited(client, admin, make_user):
    session = make_user("operator", "frida")   # signed in with "secret-123"
    uid = _uid(client, admin, "frida")
    auto = client.post(f"/api/v1/users/{uid}/tokens", headers=admin, json={"name": "script"}).json()
    r = client.post(f"/api/v1/users/{uid}/password", headers=admin, json={"password": "brand-new-pass"})
    assert r.status_code == 200, r.text
    assert r.json() == {"user_id": uid, "sessions_revoked": 1}
    # the old password and the old sign-in session no longer work; the new password and the
    # automation token do
    assert _login_status(client, "frida", "secret-123") == 401
    assert client.get("/api/v1/auth/me", headers=session).status_code == 401
    assert client.get("/api/v1/auth/me", headers=auth(auto["token"])).status_code == 200
    fresh = auth(login(client, "frida", "brand-new-pass"))
    assert client.get("/api/v1/auth/me", headers=fresh).status_code == 200
    audit = client.get("/api/v1/audit", headers=admin, params={"action": "user.password_reset"}).json()
    entry = audit["data"][0]
    assert entry["target"] == f"user:{uid}" and entry["actor"] == "user:admin"
    assert entry["detail"] == {"username": "frida", "sessions_revoked": 1}
    assert "brand-new-pass" not in str(entry)


def test_password_reset_is_admin_only_and_checks_the_password(client, admin, operator):
    uid = _uid(client, admin, "admin")
    r = client.post(f"/api/v1/users/{uid}/password", headers=operator, json={"password": "12345678"})
    assert r.status_code == 403
    r = client.post(f"/api/v1/users/{uid}/password", headers=admin, json={"password": "short"})
    assert r.status_code == 422 and r.json()["errors"][0]["loc"] == ["body", "password"]
    r = client.post("/api/v1/users/999999/password", headers=admin, json={"password": "12345678"})
    assert r.status_code == 404


def test_patch_password_is_audited_without_the_password(client, admin, make_user):
    make_user("viewer", "gus")
    uid = _uid(client, admin, "gus")
    r = client.patch(f"/api/v1/users/{uid}", headers=admin, json={"password": "another-pass-1"})
    assert r.status_code == 200
    entry = client.get("/api/v1/audit", headers=admin, params={"action": "user.update"}).json()["data"][0]
    assert entry["detail"]["password"] == "changed" and "another-pass-1" not in str(entry)


def test_token_list_names_each_token_and_a_revoked_one_leaves_it(client, admin, make_user):
    make_user("operator", "hana")
    uid = _uid(client, admin, "hana")
    made = client.post(f"/api/v1/users/{uid}/tokens", headers=admin, json={"name": "nightly script"}).json()
    rows = client.get("/api/v1/tokens", headers=admin, params={"user_id": uid}).json()
    names = {t["name"]: t for t in rows["data"]}
    assert set(names) == {"login", "nightly script"} and rows["count"] == 2
    assert names["nightly script"]["id"] == made["id"] and "token" not in names["nightly script"]
    assert client.delete(f"/api/v1/tokens/{made['id']}", headers=admin).status_code == 200
    left = client.get("/api/v1/tokens", headers=admin, params={"user_id": uid}).json()["data"]
    assert [t["name"] for t in left] == ["login"]
    every = client.get("/api/v1/tokens", headers=admin,
                       params={"user_id": uid, "include_revoked": True}).json()
    assert every["count"] == 2
    engines = client.get("/api/v1/tokens", headers=admin, params={"kind": "engine"}).json()["data"]
    assert all(t["kind"] == "engine" for t in engines)
    r = client.get("/api/v1/tokens", headers=admin, params={"kind": "robot"})
    assert r.status_code == 422 and r.json()["errors"][0]["loc"] == ["query", "kind"]


def test_failed_sign_ins_are_in_the_audit_log(client, admin, make_user):
    make_user("viewer", "ivo")
    for user, pw in (("ivo", "not-it"), ("nobody", "whatever")):
        assert _login_status(client, user, pw) == 401
    uid = _uid(client, admin, "ivo")
    client.patch(f"/api/v1/users/{uid}", headers=admin, json={"is_active": False})
    assert _login_status(client, "ivo", "secret-123") == 401
    rows = client.get("/api/v1/audit", headers=admin, params={"action": "auth.login_failed"}).json()["data"]
    got = [(e["detail"]["username"], e["detail"]["reason"]) for e in rows]
    assert got == [("ivo", "inactive user"), ("nobody", "unknown user"), ("ivo", "wrong password")]
    assert all(e["actor"].startswith("anonymous@") and "not-it" not in str(e) for e in rows)
