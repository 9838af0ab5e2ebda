"""The one settings object of the backend (pydantic-settings, read from the environment)."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

__all__ = ["Settings", "DEFAULT_SECRETS"]

# Values that must never reach production.
DEFAULT_SECRETS = {"changethis", "admin", "password", "qftlab", ""}


class Settings(BaseSettings):
    """Backend configuration; every field can be set by the environment variable of its name."""

    model_config = SettingsConfigDict(env_file=None, extra="ignore", case_sensitive=False)

    QFTLAB_HOME: Path = Path("./var")
    DATABASE_URL: str | None = None
    ENVIRONMENT: Literal["dev", "production"] = "dev"
    FIRST_ADMIN: str = "admin"
    FIRST_ADMIN_PASSWORD: str | None = None          # None: a random one is generated and printed once
    ACCESS_TOKEN_EXPIRE_MINUTES: int = Field(default=12 * 60, gt=0)
    ENGINE_HEARTBEAT_TIMEOUT: float = Field(default=5.0, gt=0)
    ENGINE_START_TIMEOUT: float = Field(default=30.0, gt=0)  # claimed, preparing, not started yet
    WATCHDOG_INTERVAL: float = Field(default=0.5, gt=0)
    STUDY_RUNNER_TIMEOUT: float = Field(default=30.0, gt=0)  # a silent study runner's study is claimable
    LIVE_RATE_HZ: float = Field(default=200.0, gt=0)  # display rows per second on the WebSocket
    LIVE_WINDOW_S: float = Field(default=10.0, gt=0)  # the recent window a late joiner gets first
    MAX_UPLOAD_BYTES: int = Field(default=20_000_000, gt=0)
    SCRYPT_N: int = Field(default=2**14, ge=2)        # password hashing cost
    # failed logins: per user name (from anywhere) and per client address, in a sliding window;
    # beyond them login answers 429 with Retry-After until the oldest failure leaves the window
    LOGIN_MAX_FAILURES_PER_USER: int = Field(default=10, ge=1)
    LOGIN_MAX_FAILURES_PER_ADDRESS: int = Field(default=30, ge=1)
    LOGIN_FAILURE_WINDOW_S: float = Field(default=300.0, gt=0)
    FRONTEND_DIR: Path | None = None                  # default: <repo>/frontend
    APPLY_MIGRATIONS: bool = True                     # create_app upgrades the schema at start
    COMPONENTS_FILE: Path | None = None               # qftlab serve's children's state, for /health

    @model_validator(mode="after")
    def _refuse_default_secrets(self) -> Settings:
        if self.ENVIRONMENT == "production":
            pw = self.FIRST_ADMIN_PASSWORD
            if pw is not None and (pw.lower() in DEFAULT_SECRETS or len(pw) < 12):
                raise ValueError("FIRST_ADMIN_PASSWORD: a default or short (< 12 chars) password is "
                                 "refused in production; unset it to get a random one")
            if self.SCRYPT_N < 2**14:
                raise ValueError("SCRYPT_N: must be >= 16384 in production")
        return self

    @property
    def database_url(self) -> str:
        """The SQLAlchemy URL: ``DATABASE_URL`` or a SQLite file under ``QFTLAB_HOME``."""
        if self.DATABASE_URL:
            url = self.DATABASE_URL
            if url.startswith("postgres://"):
                url = "postgresql+psycopg://" + url[len("postgres://"):]
            elif url.startswith("postgresql://"):
                url = "postgresql+psycopg://" + url[len("postgresql://"):]
            return url
        return f"sqlite:///{(self.QFTLAB_HOME / 'qftlab.db').resolve()}"

    def ensure_home(self) -> Path:
        """Create ``QFTLAB_HOME`` (and missing parents) 0700 if it does not exist: it holds the SQLite
        database, the engine token and the engines' spill files. An existing directory is left."""
        self.QFTLAB_HOME.mkdir(mode=0o700, parents=True, exist_ok=True)
        return self.QFTLAB_HOME

    @property
    def frontend_dir(self) -> Path:
        return self.FRONTEND_DIR or Path(__file__).resolve().parents[2] / "frontend"
