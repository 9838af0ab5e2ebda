"""Fixtures: a fresh database per test (SQLite file, or a fresh Postgres schema), the app, clients."""

from __future__ import annotations

import atexit
import secrets

import pytest
import sqlalchemy as sa
from bt_utils import auth, login, make_test_settings, sqlite_db
from fastapi.testclient import TestClient

from backend.core.db import make_engine, run_migrations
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


PG_SCHEMA = "qft"            # the schema inside each test database
_PG_TEMPLATE: list[str] = []


def _pg_url(database: str) -> str:
    return PG_URL.rsplit("/", 1)[0] + "/" + database


def _drop_database(name: str) -> None:
    admin = sa.create_engine(PG_URL, isolation_level="AUTOCOMMIT")
    with admin.connect() as c:
        c.execute(sa.text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
    admin.dispose()


def pg_template() -> str:
    """A Postgres database the migrations brought to head once per test process (as the SQLite
    template in bt_utils, and for the same reason: all migrations per test cost seconds on this
    box); each test gets ``CREATE DATABASE ... TEMPLATE`` of it, a fresh copy in ~0.2 s."""
    if not _PG_TEMPLATE:
        name = f"qft_template_{secrets.token_hex(4)}"
        admin = sa.create_engine(PG_URL, isolation_level="AUTOCOMMIT")
        with admin.connect() as c:
            c.execute(sa.text(f'CREATE DATABASE "{name}"'))
        admin.dispose()
        atexit.register(_drop_database, name)
        plain = sa.create_engine(_pg_url(name), isolation_level="AUTOCOMMIT")
        with plain.connect() as c:
            c.execute(sa.text(f'CREATE SCHEMA "{PG_SCHEMA}"'))
        plain.dispose()
        engine = make_engine(_pg_url(name), schema=PG_SCHEMA)
        run_migrations(engine)
        engine.dispose()   # a template may have no session open while it is copied
        _PG_TEMPLATE.append(name)
    return _PG_TEMPLATE[0]


@pytest.fixture
def pg_database():
    """A fresh Postgres database copied from the migrated template (dropped after): yields its URL."""
    name = f"t_{secrets.token_hex(6)}"
    template = pg_template()
    admin = sa.create_engine(PG_URL, isolation_level="AUTOCOMMIT")
    with admin.connect() as c:
        c.execute(sa.text(f'CREATE DATABASE "{name}" TEMPLATE "{template}"'))
    admin.dispose()
    try:
        yield _pg_url(name)
    finally:
        _drop_database(name)


@pytest.fixture(params=["sqlite", pytest.param("postgres", marks=pytest.mark.postgres)])
def db(request, tmp_path):
    """(settings, engine) on SQLite or on a fresh Postgres database, each a copy of a database the
    migrations made (the app's own upgrade at start-up then finds it at head)."""
    settings = make_test_settings(tmp_path)
    if request.param == "sqlite":
        yield from sqlite_db(tmp_path)
    else:
        url = request.getfixturevalue("pg_database")
        engine = make_engine(url, schema=PG_SCHEMA)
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


