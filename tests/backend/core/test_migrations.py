"""Migrations: upgrade and downgrade cleanly on SQLite and Postgres; the migrated schema is the
models' schema (no drift), so migrations really are the only way the schema is made."""

from __future__ import annotations

import sqlalchemy as sa
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext

from backend.core.db import downgrade_migrations, run_migrations
from backend.models import Base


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
