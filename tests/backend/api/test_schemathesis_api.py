"""Schemathesis against the OpenAPI schema: generated requests to every operation (as an admin,
or an engine for the engine API) never get a 5xx, and every answer is one the schema documents:
its status code, content type and body (the 422 body, the 401/403/404/409 answers; issue 11).
At least 1000 requests in total."""

from __future__ import annotations

import shutil
import tempfile

import pytest
import schemathesis
from hypothesis import HealthCheck, settings
from schemathesis.checks import (
    content_type_conformance,
    not_a_server_error,
    response_schema_conformance,
    status_code_conformance,
)
from sqlalchemy import update

from backend.core.config import Settings
from backend.core.db import make_engine
from backend.crud.users import issue_token, resolve_token
from backend.main import create_app
from backend.models import User

EXAMPLES = 30
CALLS = {"n": 0, "ops": set()}


# The app is built at collection (schemathesis' pytest integration needs the schema then; its
# fixture-based loader does not work with this pytest). One temporary SQLite database, removed
# when the module is done.
_HOME = tempfile.mkdtemp(prefix="qftlab-schemathesis-")
_SETTINGS = Settings(QFTLAB_HOME=_HOME, SCRYPT_N=1024, FIRST_ADMIN_PASSWORD="admin-pass-123")
_ENGINE = make_engine(_SETTINGS.database_url)
APP = create_app(_SETTINGS, _ENGINE, announce=lambda m: None)
schema = schemathesis.openapi.from_asgi("/openapi.json", APP)


@pytest.fixture(scope="module")
def st_app():
    yield APP
    _ENGINE.dispose()
    shutil.rmtree(_HOME, ignore_errors=True)


TOKENS: dict[str, str] = {}


def _headers(app, path: str) -> dict:
    """An admin (or engine) token; re-issued when a generated call revoked it (DELETE /tokens/{id},
    logout) and the admin restored when a generated PATCH /users/1 demoted or deactivated it."""
    kind = "engine" if path.startswith("/api/v1/engine/") else "user"
    with app.state.sessionmaker() as s:
        tok = TOKENS.get(kind)
        p = resolve_token(s, tok) if tok else None
        if p is None or (kind == "user" and p.user.role != "admin"):
            s.execute(update(User).where(User.username == "admin").values(role="admin", is_active=True))
            admin = s.query(User).filter_by(username="admin").one()
            _, tok = issue_token(s, kind=kind, user=None if kind == "engine" else admin, name="schemathesis")
            s.commit()
            TOKENS[kind] = tok
    return {"Authorization": f"Bearer {tok}"}


@schema.parametrize()
@settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=list(HealthCheck))
def test_no_server_errors(case, st_app):
    CALLS["n"] += 1
    CALLS["ops"].add((case.method, case.path))
    case.headers = {**(case.headers or {}), **_headers(st_app, case.path)}
    case.call_and_validate(checks=[not_a_server_error, status_code_conformance, content_type_conformance,
                                   response_schema_conformance])


def test_enough_requests_were_generated(st_app):
    n_ops = sum(len(v) for v in st_app.openapi()["paths"].values())
    if len(CALLS["ops"]) < n_ops:
        pytest.fail(f"run the whole module: only {len(CALLS['ops'])} of {n_ops} operations ran")
    assert CALLS["n"] >= 1000, CALLS["n"]
