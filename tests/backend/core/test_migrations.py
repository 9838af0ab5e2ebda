"""Migrations: upgrade and downgrade cleanly on SQLite and Postgres; the migrated schema is the
models' schema (no drift), so migrations really are the only way the schema is made."""

from __future__ import annotations

import pytest
import sqlalchemy as sa
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from bt_utils import make_test_settings

from backend.core.db import downgrade_migrations, make_engine, run_migrations
from backend.models import Base


@pytest.fixture(params=["sqlite", pytest.param("postgres", marks=pytest.mark.postgres)])
def db(request, tmp_path):
    """(settings, engine) on an EMPTY database: these tests run the migrations themselves (the
    other tests start from a copy of an already migrated one)."""
    settings = make_test_settings(tmp_path)
    if request.param == "sqlite":
        engine = make_engine(settings.database_url)
    else:
        url, schema = request.getfixturevalue("pg_schema")
        engine = make_engine(url, schema=schema)
    yield settings, engine
    engine.dispose()


def _tables(engine) -> set[str]:
    return set(sa.inspect(engine).get_table_names())


def test_upgrade_downgrade_upgrade(db):
    _, engine = db
    run_migrations(engine)
    assert set(Base.metadata.tables) <= _tables(engine)
    with engine.connect() as c:
        diff = compare_metadata(MigrationContext.configure(c), Base.metadata)
    assert diff == [], diff
    downgrade_migrations(engine, "base")
    assert _tables(engine) <= {"alembic_version"}
    run_migrations(engine)
    assert set(Base.metadata.tables) <= _tables(engine)


def test_app_start_is_idempotent(db):
    from backend.main import create_app

    settings, engine = db
    msgs = []
    create_app(settings, engine, announce=msgs.append)
    create_app(settings, engine, announce=msgs.append)
    assert sum("created admin" in m for m in msgs) == 1


def _runs_columns(engine) -> set[str]:
    return {c["name"] for c in sa.inspect(engine).get_columns("runs")}


def test_0003_fail_cause_backfilled_from_reasons_and_dropped_on_downgrade(db):
    """Runs failed before 0003 get their cause from the reason the code wrote then; other runs
    none. Downgrading to 0002 drops the column and keeps the runs."""
    _, engine = db
    run_migrations(engine, "0002")
    assert "fail_cause" not in _runs_columns(engine)
    reasons = {  # reason -> (state, cause expected after 0003)
        "engine heartbeat lost": ("failed", "engine_lost"),
        "engine heartbeat lost; 40 samples recovered afterwards from the engine's spill file after its "
        "restart": ("failed", "engine_lost"),
        "refused: stroke_m: 0.5 exceeds the rig's hard limit": ("failed", "engine_refused"),
        "loop process died (signal 9)": ("failed", "loop_died"),
        "RuntimeError: boom": ("failed", "engine_error"),
        None: ("failed", "engine_error"),
        "e-stop (user:op) (step 12)": ("aborted", None),
        "cancelled by user:op": ("cancelled", None),
        "engine heartbeat lost?": ("completed", None),   # only failed runs have a cause
    }
    run_cols = ("experiment_id, state, priority, record, controller, rig, mode, hardware, spec, n_steps, "
                "step, progress, stored_until, n_stored, created_at, abort_requested, reason")
    with engine.begin() as c:
        c.execute(sa.text("INSERT INTO experiments (name, request, created_at) "
                          "VALUES ('old', '{}', CURRENT_TIMESTAMP)"))
        exp_id = c.execute(sa.text("SELECT max(id) FROM experiments")).scalar()
        ids = {}
        for reason, (state, _) in reasons.items():
            c.execute(sa.text(f"INSERT INTO runs ({run_cols}) VALUES (:e, :s, 0, 'elcentro', "
                              f"'passive-on', 'virtual', 'fast', false, '{{}}', 0, 0, 0, 0, 0, "
                              f"CURRENT_TIMESTAMP, false, :r)"),
                      {"e": exp_id, "s": state, "r": reason})
            ids[reason] = c.execute(sa.text("SELECT max(id) FROM runs")).scalar()
    run_migrations(engine, "0003")
    with engine.connect() as c:
        got = dict(c.execute(sa.text("SELECT id, fail_cause FROM runs")).all())
    assert {r: got[ids[r]] for r in reasons} == {r: cause for r, (_, cause) in reasons.items()}
    downgrade_migrations(engine, "0002")
    assert "fail_cause" not in _runs_columns(engine)
    with engine.connect() as c:
        assert c.execute(sa.text("SELECT count(*) FROM runs")).scalar() == len(reasons)
    run_migrations(engine)
    assert "fail_cause" in _runs_columns(engine)


def test_0004_binds_existing_engine_tokens_to_their_engine(db):
    """Tokens that registered an engine before 0004 are bound to it (the lowest-id one of several)."""
    _, engine = db
    run_migrations(engine, "0002")
    with engine.begin() as c:
        for tid in (1, 2, 3):
            c.execute(sa.text("INSERT INTO api_tokens (id, token_hash, kind, name, scopes, revoked, "
                              "created_at) VALUES (:i, :h, 'engine', 't', 'engine', false, "
                              "CURRENT_TIMESTAMP)"),
                      {"i": tid, "h": f"h{tid}"})
        for eid, name, tok in ((1, "solo", 1), (2, "first", 2), (3, "second", 2)):
            c.execute(sa.text("INSERT INTO engines (id, name, token_id, registered_at, last_seen) "
                              "VALUES (:i, :n, :t, CURRENT_TIMESTAMP, CURRENT_TIMESTAMP)"),
                      {"i": eid, "n": name, "t": tok})
    run_migrations(engine)
    with engine.connect() as c:
        got = dict(c.execute(sa.text("SELECT id, engine_name FROM api_tokens ORDER BY id")).all())
    assert got == {1: "solo", 2: "first", 3: None}
    downgrade_migrations(engine, "0002")
    assert "engine_name" not in {col["name"] for col in sa.inspect(engine).get_columns("api_tokens")}
