"""Settings refuse default secrets in production; passwords and tokens hashed."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from backend.core.config import Settings
from backend.core.security import hash_password, hash_token, new_token, verify_password


def test_production_refuses_default_password():
    with pytest.raises(ValidationError, match="FIRST_ADMIN_PASSWORD"):
        Settings(ENVIRONMENT="production", FIRST_ADMIN_PASSWORD="changethis")
    Settings(ENVIRONMENT="production", FIRST_ADMIN_PASSWORD="a-long-random-pass")
    Settings(ENVIRONMENT="dev", FIRST_ADMIN_PASSWORD="changethis")


def test_production_refuses_weak_hashing():
    with pytest.raises(ValidationError, match="SCRYPT_N"):
        Settings(ENVIRONMENT="production", SCRYPT_N=1024)


def test_database_url_default_and_postgres(tmp_path):
    assert Settings(QFTLAB_HOME=tmp_path).database_url == f"sqlite:///{tmp_path.resolve()}/qftlab.db"
    assert Settings(DATABASE_URL="postgresql://u@h/d").database_url == "postgresql+psycopg://u@h/d"


def test_env_var_names(monkeypatch):
    monkeypatch.setenv("ENGINE_HEARTBEAT_TIMEOUT", "2.5")
    monkeypatch.setenv("ENVIRONMENT", "dev")
    assert Settings().ENGINE_HEARTBEAT_TIMEOUT == 2.5
    monkeypatch.setenv("ENGINE_HEARTBEAT_TIMEOUT", "-1")
    with pytest.raises(ValidationError, match="ENGINE_HEARTBEAT_TIMEOUT"):
        Settings()


def test_password_hash_roundtrip():
    h = hash_password("s3cret", n=1024)
    assert h.startswith("scrypt$1024$") and "s3cret" not in h
    assert verify_password("s3cret", h) and not verify_password("s3cre", h)
    assert not verify_password("x", "garbage")
    assert hash_password("s3cret", n=1024) != h      # salted


def test_tokens_random_and_hashed():
    a, b = new_token(), new_token()
    assert a != b and len(a) > 40 and len(hash_token(a)) == 64 and hash_token(a) != hash_token(b)


def test_data_directory_and_sqlite_database_are_private(tmp_path):
    """Issue 11: QFTLAB_HOME and the SQLite file (password hashes, every run) were world-readable;
    they are created 0700 / 0600 (the WAL files SQLite makes take the database file's mode)."""
    from backend.main import create_app

    home = tmp_path / "lab" / "var"
    settings = Settings(QFTLAB_HOME=home, SCRYPT_N=1024, FIRST_ADMIN_PASSWORD="admin-pass-123")
    app = create_app(settings, announce=lambda m: None)
    with app.state.sessionmaker() as s:
        from sqlalchemy import text

        s.execute(text("SELECT 1"))
    assert home.stat().st_mode & 0o777 == 0o700
    for f in home.glob("qftlab.db*"):
        assert f.stat().st_mode & 0o777 == 0o600, f
    app.state.engine.dispose()


def test_a_second_pool_on_a_sqlite_file_keeps_the_first_ones_locks(tmp_path):
    """Opening (and closing) a descriptor of a SQLite file drops every POSIX lock this process
    holds on it: making the run path's pool must never touch the file of a live database. (Found
    by the load benchmark: another process closing its last connection then took the database
    for unused and deleted its WAL -- "disk I/O error" for every request after.)"""
    import subprocess
    import sys

    from sqlalchemy import text

    from backend.core.db import make_engine, sibling_engine

    db = tmp_path / "x.db"
    engine = make_engine(f"sqlite:///{db}")
    with engine.connect() as c:          # WAL mode; the pooled connection stays open (its lock held)
        c.execute(text("CREATE TABLE t (x INTEGER)"))
        c.commit()
    run = sibling_engine(engine, "run")
    # another process writes and closes: with our locks held it must leave the WAL in place
    subprocess.run([sys.executable, "-c", "import sqlite3, sys; c = sqlite3.connect(sys.argv[1]); "
                    "c.execute('INSERT INTO t VALUES (1)'); c.commit(); c.close()", str(db)],
                   check=True, timeout=60)
    assert (tmp_path / "x.db-wal").exists() and (tmp_path / "x.db-shm").exists()
    with engine.connect() as c:
        assert c.execute(text("SELECT count(*) FROM t")).scalar() == 1
    run.dispose()
    engine.dispose()
