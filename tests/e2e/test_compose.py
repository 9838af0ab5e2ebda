"""docker-compose.yml: valid, the expected services from one Dockerfile, and every command it runs
exists and starts natively (Docker cannot run here): host names and ports are mapped to
127.0.0.1 and free ports, Postgres to a SQLite file."""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys

import pytest
import yaml
from e2e_procs import ROOT, free_port, wait_line

COMPOSE = yaml.safe_load((ROOT / "docker-compose.yml").read_text())


def _argv(cmd) -> list[str]:
    return list(cmd) if isinstance(cmd, list) else shlex.split(cmd)


def test_services_and_healthchecks():
    svc = COMPOSE["services"]
    assert set(svc) == {"postgres", "backend", "engine", "rig-emulator"}
    assert "pg_isready" in " ".join(_argv(svc["postgres"]["healthcheck"]["test"]))
    assert svc["backend"]["depends_on"]["postgres"]["condition"] == "service_healthy"
    assert svc["engine"]["depends_on"]["backend"]["condition"] == "service_healthy"
    for name in ("backend", "engine", "rig-emulator"):
        assert svc[name]["build"] == ".", name
    assert (ROOT / "Dockerfile").exists()
    assert svc["backend"]["environment"]["DATABASE_URL"].startswith("postgresql://")
    # backend: migrations first, then the server
    backend_cmd = _argv(svc["backend"]["command"])[-1]
    assert backend_cmd.index("alembic upgrade head") < backend_cmd.index("qftlab serve")


def _native(argv: list[str], mapping: dict[str, str]) -> list[str]:
    out = []
    for a in argv:
        for k, v in mapping.items():
            a = a.replace(k, v)
        out.append(a)
    if out and out[0] == "qftlab":
        out = [sys.executable, "-m", "qftlab"] + out[1:]
    elif out and out[0] == "alembic":
        out = [sys.executable, "-m", "alembic"] + out[1:]
    return out


def test_dockerfile_cmd_is_a_qftlab_command():
    cmd = re.search(r'^CMD (\[.*\])$', (ROOT / "Dockerfile").read_text(), re.M).group(1)
    import json

    argv = json.loads(cmd)
    assert argv[:2] == ["qftlab", "serve"]
    r = subprocess.run(_native(argv, {}) + ["--help"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "--host" in r.stdout


@pytest.mark.slow
def test_every_command_starts_natively(tmp_path):
    svc = COMPOSE["services"]
    port, rig_port = free_port(), free_port()
    home = tmp_path / "home"
    mapping = {"http://backend:8000": f"http://127.0.0.1:{port}",
               "rig-emulator:9000": f"127.0.0.1:{rig_port}",
               "/var/qftlab": str(home), "0.0.0.0": "127.0.0.1", "--port 8000": f"--port {port}",
               "http://127.0.0.1:8000": f"http://127.0.0.1:{port}"}
    env = {**os.environ, "QFTLAB_HOME": str(home), "PYTHONUNBUFFERED": "1",
           "DATABASE_URL": f"sqlite:///{tmp_path / 'compose.db'}"}
    procs = []
    try:
        # backend: "sh -c 'alembic upgrade head && qftlab serve ...'", each part natively
        parts = _argv(svc["backend"]["command"])[-1].split("&&")
        migrate = _native(shlex.split(parts[0]), mapping)
        r = subprocess.run(migrate, cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stderr
        serve = _native(shlex.split(parts[1].replace("--port 8000", f"--port {port}")), mapping)
        procs.append(subprocess.Popen(serve, cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                                      stderr=subprocess.STDOUT, text=True))
        wait_line(procs[-1], "qftlab serving on", 60)
        assert (home / "engine-token").exists()
        health = _native(_argv(svc["backend"]["healthcheck"]["test"])[1:], mapping)
        health = [sys.executable] + health[1:]
        assert subprocess.run(health, timeout=30).returncode == 0
        emu = _argv(svc["rig-emulator"]["command"])
        emu = _native([a if a != "9000" else str(rig_port) for a in emu], mapping)
        procs.append(subprocess.Popen(emu, cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                                      stderr=subprocess.STDOUT, text=True))
        wait_line(procs[-1], "rig-emulator listening on", 60)
        eng = _native(_argv(svc["engine"]["command"]), mapping)
        procs.append(subprocess.Popen(eng, cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                                      stderr=subprocess.STDOUT, text=True))
        wait_line(procs[-1], "engine registered as", 60)
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
            p.stdout.close()
