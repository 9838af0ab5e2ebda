"""Fixtures: a fresh database per test (SQLite file, or a fresh Postgres schema), the app, clients."""

from __future__ import annotations

import secrets

import pytest
import sqlalchemy as sa
from bt_utils import auth, login, make_test_settings, sqlite_db
from fastapi.testclient import TestClient

from backend.core.db import make_engine
from backend.main import create_app

PG_URL = "postgresql+psycopg://postgres@127.0.0.1:5432/test"


def pg_available() -> bool:
    try:
        e = sa.create_engine(PG_URL, connect_args={"connect_timeout": 2})
        with e.connect():
            pass
        e.dispose()
        return True
    except Exception:  # noqa: BLE001
        return False


@pytest.fixture
def pg_schema():
    """A fresh Postgres schema (dropped after): yields (url, schema)."""
    schema = f"t_{secrets.token_hex(6)}"
    admin = sa.create_engine(PG_URL, isolation_level="AUTOCOMMIT")
    with admin.connect() as c:
        c.execute(sa.text(f'CREATE SCHEMA "{schema}"'))
    try:
        yield PG_URL, schema
    finally:
        with admin.connect() as c:
            c.execute(sa.text(f'DROP SCHEMA "{schema}" CASCADE'))
        admin.dispose()


@pytest.fixture(params=["sqlite", pytest.param("postgres", marks=pytest.mark.postgres)])
def db(request, tmp_path):
    """(settings, engine) on SQLite or on a fresh Postgres schema."""
    settings = make_test_settings(tmp_path)
    if request.param == "sqlite":
        yield from sqlite_db(tmp_path)
    else:
        pg = request.getfixturevalue("pg_schema")
        engine = make_engine(pg[0], schema=pg[1])
        yield settings, engine
        engine.dispose()


@pytest.fixture
def app(db):
    settings, engine = db
    return create_app(settings, engine, announce=lambda msg: None)


@pytest.fixture
def client(app):
    with TestClient(app) as c:
        yield c


@pytest.fixture
def admin(client) -> dict:
    return auth(login(client))


@pytest.fixture
def make_user(client, admin):
    def make(role: str, username: str | None = None) -> dict:
        username = username or f"{role}-{secrets.token_hex(3)}"
        r = client.post("/api/v1/users", headers=admin, json={"username": username, "password": "secret-123",
                                                              "role": role})
        assert r.status_code == 201, r.text
        return auth(login(client, username, "secret-123"))

    return make


@pytest.fixture
def operator(make_user) -> dict:
    return make_user("operator")


@pytest.fixture
def viewer(make_user) -> dict:
    return make_user("viewer")


@pytest.fixture
def engine_headers(client, admin) -> dict:
    r = client.post("/api/v1/engines/tokens", headers=admin, json={"name": "test-engine"})
    assert r.status_code == 201, r.text
    return auth(r.json()["token"])


@pytest.fixture
def engine_id(client, engine_headers) -> int:
    r = client.post("/api/v1/engine/register", headers=engine_headers, json={
        "name": f"eng-{secrets.token_hex(3)}",
        "rigs": [{"name": "virtual", "kind": "virtual", "hardware": False, "limits": {}},
                 {"name": "shake-table", "kind": "network", "hardware": True, "limits": {"xp_max_m": 0.02}}]})
    assert r.status_code == 200, r.text
    return r.json()["engine_id"]


