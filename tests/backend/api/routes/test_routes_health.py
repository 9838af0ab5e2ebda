"""GET /health: the database, and with a supervisor's status file (``qftlab serve``) each
component's state -- ``degraded`` while one is not running, ``unknown`` when the file is stale."""

from __future__ import annotations

import json
import time

import pytest

from backend.core.components import STALE_S


def _write(path, states: dict, age_s: float = 0.0):
    comps = {name: {"state": st, "pid": 100 + i, "restarts": 0, "last_exit": None, "since": time.time()}
             for i, (name, st) in enumerate(states.items())}
    path.write_text(json.dumps({"format": 1, "supervisor_pid": 1, "updated_at": time.time(),
                                "updated_mono": time.monotonic() - age_s, "components": comps}))


def test_without_a_supervisor_health_is_the_database_only(client):
    r = client.get("/api/v1/health")
    assert r.status_code == 200 and r.json()["status"] == "ok" and "components" not in r.json()


@pytest.fixture
def status_file(app, tmp_path):
    path = tmp_path / "components.json"
    app.state.settings = app.state.settings.model_copy(update={"COMPONENTS_FILE": path})
    return path


@pytest.mark.parametrize("states,status", [
    ({"rig-emulator": "running", "engine": "running"}, "ok"),
    ({"rig-emulator": "running", "engine": "restarting"}, "degraded"),
    ({"rig-emulator": "starting", "engine": "running"}, "degraded"),
], ids=["all-running", "engine-restarting", "emulator-starting"])
def test_health_reports_each_component_and_degraded_while_one_is_down(client, status_file, states, status):
    _write(status_file, states)
    r = client.get("/api/v1/health")
    assert r.status_code == 200   # the backend itself serves
    body = r.json()
    assert body["status"] == status and body["database"] == "ok"
    assert {k: v["state"] for k, v in body["components"].items()} == states
    assert body["components"]["engine"]["pid"] == 101


def test_a_stale_or_missing_status_file_is_degraded(client, status_file):
    r = client.get("/api/v1/health").json()
    assert r["status"] == "degraded" and "no status file" in r["components"]["supervisor"]
    _write(status_file, {"engine": "running"}, age_s=STALE_S + 5)
    r = client.get("/api/v1/health").json()
    assert r["status"] == "degraded" and r["components"]["engine"]["state"] == "unknown"
    assert "not reporting" in r["components"]["supervisor"]
    status_file.write_text("{not json")
    r = client.get("/api/v1/health")
    assert r.status_code == 200 and r.json()["status"] == "degraded"
