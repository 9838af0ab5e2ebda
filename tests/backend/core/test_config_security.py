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
