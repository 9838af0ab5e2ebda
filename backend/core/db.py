"""Database infrastructure: engine creation (SQLite or Postgres), sessions, migrations.

Two pools per backend process: ``api`` for user requests and ``run`` for the run path (engine
ingest and the heartbeat watchdog), so no amount of user traffic can keep an engine's samples
or heartbeats waiting for a connection (`sibling_engine` makes the second one).
"""

from __future__ import annotations

import os
import weakref
from datetime import UTC, datetime
from pathlib import Path

from sqlalchemy import create_engine, event
from sqlalchemy.engine import Engine
from sqlalchemy.orm import Session, sessionmaker

__all__ = ["make_engine", "sibling_engine", "make_sessionmaker", "run_migrations", "downgrade_migrations",
           "utcnow", "ensure_private_file", "ALEMBIC_INI", "MIGRATIONS_DIR", "POOLS"]

ROOT = Path(__file__).resolve().parents[2]
ALEMBIC_INI = ROOT / "alembic.ini"
MIGRATIONS_DIR = ROOT / "migrations"


def utcnow() -> datetime:
    """Naive UTC now (stored the same way on SQLite and Postgres)."""
    return datetime.now(UTC).replace(tzinfo=None)


# Pool sizes by role. The api pool has a connection for every thread of the request thread pool
# (anyio's default 40) that can hold one, so a request waits for a thread, never for a connection;
# the run pool serves the run path's own limiter (backend.main.RUN_THREADS).
POOLS = {"api": {"pool_size": 10, "max_overflow": 32, "pool_timeout": 30},
         "run": {"pool_size": 4, "max_overflow": 8, "pool_timeout": 30}}
_MADE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()   # engine -> (url, schema)


def ensure_private_file(path: Path) -> None:
    """Create ``path`` (and missing parent directories) readable by this user only: directories
    0700, the file 0600. An existing file is narrowed to 0600 (never opened: closing any
    descriptor of a SQLite file drops this process's locks on it); existing directories are left."""
    path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
    if not path.exists():
        try:
            os.close(os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o600))
        except FileExistsError:   # another process made it meanwhile
            pass
    os.chmod(path, 0o600)


def make_engine(url: str, schema: str | None = None, role: str = "api") -> Engine:
    """Create an engine; ``schema`` sets the Postgres search_path (tests use one schema each);
    ``role`` ("api" or "run") sizes its pool (`POOLS`). A SQLite file is created 0600 in a
    0700 directory (it holds password hashes and every run)."""
    pool = POOLS[role]
    if url.startswith("sqlite"):
        path = url.split("///", 1)[-1]
        memory = not path or path == ":memory:"
        if not memory:
            ensure_private_file(Path(path))
        engine = create_engine(url, connect_args={"check_same_thread": False, "timeout": 30},
                               **({} if memory else pool))

        @event.listens_for(engine, "connect")
        def _pragmas(dbapi_conn, _record):  # noqa: ANN001
            cur = dbapi_conn.cursor()
            cur.execute("PRAGMA journal_mode=WAL")
            cur.execute("PRAGMA synchronous=NORMAL")
            cur.execute("PRAGMA foreign_keys=ON")
            cur.execute("PRAGMA busy_timeout=30000")
            cur.close()

        _MADE[engine] = (url, schema)
        return engine
    connect_args = {"options": f"-csearch_path={schema}"} if schema else {}
    engine = create_engine(url, pool_pre_ping=True, connect_args=connect_args, **pool)
    _MADE[engine] = (url, schema)
    return engine


def sibling_engine(engine: Engine, role: str = "run") -> Engine:
    """A second engine, with a pool of its own sized for ``role``, on the database of ``engine``
    (one `make_engine` made); ``engine`` itself for any other engine."""
    made = _MADE.get(engine)
    if made is None:
        return engine
    return make_engine(made[0], schema=made[1], role=role)


def make_sessionmaker(engine: Engine) -> sessionmaker[Session]:
    return sessionmaker(engine, expire_on_commit=False)


def _alembic_config(engine: Engine):
    from alembic.config import Config

    cfg = Config(str(ALEMBIC_INI)) if ALEMBIC_INI.exists() else Config()
    cfg.set_main_option("script_location", str(MIGRATIONS_DIR))
    cfg.attributes["engine"] = engine
    return cfg


def run_migrations(engine: Engine, revision: str = "head") -> None:
    """``alembic upgrade`` on this engine: the only way the schema is made."""
    from alembic import command

    command.upgrade(_alembic_config(engine), revision)


def downgrade_migrations(engine: Engine, revision: str = "base") -> None:
    from alembic import command

    command.downgrade(_alembic_config(engine), revision)
