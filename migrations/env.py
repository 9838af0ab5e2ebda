"""Alembic environment: uses the engine handed in by backend.core.db, else the Settings URL."""

from __future__ import annotations

from alembic import context

from backend.models import Base

target_metadata = Base.metadata
config = context.config


def run() -> None:
    engine = config.attributes.get("engine")
    if engine is None:
        from backend.core.config import Settings
        from backend.core.db import make_engine

        engine = make_engine(Settings().database_url)
    with engine.connect() as connection:
        context.configure(connection=connection, target_metadata=target_metadata,
                          render_as_batch=connection.dialect.name == "sqlite")
        with context.begin_transaction():
            context.run_migrations()
        connection.commit()


run()
