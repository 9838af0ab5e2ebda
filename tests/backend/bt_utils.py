"""Helpers shared by the backend tests (factories for tokens, runs, sample rows)."""

from __future__ import annotations

import atexit
import shutil
import tempfile
from pathlib import Path

import numpy as np

from backend.core.config import Settings
from backend.core.db import make_engine, run_migrations
from rt_engine.core.channels import CHANNEL_NAMES, N_CHANNELS


def login(client, username="admin", password="admin-pass-123") -> str:
    r = client.post("/api/v1/auth/token", data={"username": username, "password": password})
    assert r.status_code == 200, r.text
    return r.json()["access_token"]


def auth(token: str) -> dict:
    return {"Authorization": f"Bearer {token}"}


def queue(client, headers, **spec) -> list[int]:
    body = {"record": "elcentro", "controller": "clipped-qft", "duration": 1.0, **spec}
    r = client.post("/api/v1/experiments", headers=headers, json=body)
    assert r.status_code == 201, r.text
    return r.json()["run_ids"]


def rows(start: int, n: int) -> np.ndarray:
    """Deterministic sample rows: column 0 is the time at dt = 5e-4, the others encode (row, col)."""
    idx = np.arange(start, start + n, dtype=float)[:, None]
    a = idx * 1000.0 + np.arange(N_CHANNELS)[None, :]
    a[:, 0] = idx[:, 0] * 5e-4
    return a


def run_to_running(client, eng_h, engine_id, n_steps=100) -> int:
    r = client.post("/api/v1/engine/claim", headers=eng_h, json={"engine_id": engine_id})
    assert r.status_code == 200, r.text
    run_id = r.json()["run_id"]
    r = client.post(f"/api/v1/engine/runs/{run_id}/start", headers=eng_h,
                    json={"snapshot": {"dt": 5e-4}, "n_steps": n_steps, "channels": list(CHANNEL_NAMES)})
    assert r.status_code == 200, r.text
    return run_id


def send(client, eng_h, run_id, start, n):
    r = client.post(f"/api/v1/engine/runs/{run_id}/samples?start={start}",
                    headers={**eng_h, "Content-Type": "application/octet-stream"},
                    content=rows(start, n).astype("<f8").tobytes())
    assert r.status_code == 200, r.text
    return r.json()


def make_test_settings(tmp_path) -> Settings:
    return Settings(QFTLAB_HOME=tmp_path, SCRYPT_N=1024, FIRST_ADMIN_PASSWORD="admin-pass-123",
                    ENGINE_HEARTBEAT_TIMEOUT=5.0)


_TEMPLATE: list[Path] = []


def migrated_sqlite_template() -> Path:
    """A SQLite file the migrations brought to head once per test process.

    Why: the schema is only ever made by the migrations (as in production), and running all of
    them per test (SQLite's batch ALTERs copy tables) cost about a second each, a quarter of
    the suite. A copy of this file is the same fresh database; the app's own upgrade then finds
    it at head and does nothing. `tests/backend/core/test_migrations.py` still runs them from
    an empty file."""
    if not _TEMPLATE:
        home = Path(tempfile.mkdtemp(prefix="qftlab-template-"))
        atexit.register(shutil.rmtree, home, True)
        settings = make_test_settings(home)
        engine = make_engine(settings.database_url)
        run_migrations(engine)
        engine.dispose()   # the last connection closed: the WAL is checkpointed into the file
        path = Path(settings.database_url.removeprefix("sqlite:///"))
        assert not path.with_name(path.name + "-wal").exists(), "template left a WAL behind"
        _TEMPLATE.append(path)
    return _TEMPLATE[0]


def sqlite_db(tmp_path):
    """(settings, engine) on a fresh SQLite file (a copy of the migrated template); modules whose
    subject is not the data layer override ``db`` with this (the data layer itself runs on both
    databases)."""
    settings = make_test_settings(tmp_path)
    target = Path(settings.database_url.removeprefix("sqlite:///"))
    target.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
    shutil.copyfile(migrated_sqlite_template(), target)
    engine = make_engine(settings.database_url)
    yield settings, engine
    engine.dispose()
