"""docker-compose.yml: valid, the expected services from one Dockerfile, and every command it runs
exists and starts natively (Docker cannot run here): host names and ports are mapped to
127.0.0.1 and free ports, Postgres to a SQLite file."""

from __future__ import annotations

import os
import re
import shlex
import socket
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from support.procs import ROOT, Proc, free_port, stop_all

COMPOSE = yaml.safe_load((ROOT / "docker-compose.yml").read_text())


def _argv(cmd) -> list[str]:
    return list(cmd) if isinstance(cmd, list) else shlex.split(cmd)


def test_services_and_healthchecks():
    svc = COMPOSE["services"]
    assert set(svc) == {"postgres", "backend", "engine", "rig-emulator", "dask-scheduler", "dask-worker",
                        "study-runner"}
    assert "pg_isready" in " ".join(_argv(svc["postgres"]["healthcheck"]["test"]))
    assert svc["backend"]["depends_on"]["postgres"]["condition"] == "service_healthy"
    assert svc["engine"]["depends_on"]["backend"]["condition"] == "service_healthy"
    for name in ("backend", "engine", "rig-emulator", "dask-scheduler", "dask-worker", "study-runner"):
        assert svc[name]["build"] == ".", name
    assert svc["study-runner"]["depends_on"]["backend"]["condition"] == "service_healthy"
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
    elif out and out[0] == "dask":
        out = [str(Path(sys.executable).with_name("dask"))] + out[1:]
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


def test_the_demo_rig_is_serves():
    """The compose emulator and the engine's emulator rig are `qftlab serve`'s demo rig."""
    from qftlab.commands.serve import demo_emulator_args, demo_rig_arg

    svc = COMPOSE["services"]
    emu = _argv(svc["rig-emulator"]["command"])
    assert emu[0] == "qftlab" and emu[emu.index("--host") + 1] == "0.0.0.0"
    del emu[emu.index("--host"):emu.index("--host") + 2]
    assert emu[1:] == demo_emulator_args(9000)
    eng = _argv(svc["engine"]["command"])
    assert demo_rig_arg(9000, "rig-emulator") in eng[eng.index("--rig") + 1].split(",")


@pytest.mark.slow
def test_every_command_starts_natively(tmp_path):
    svc = COMPOSE["services"]
    port, rig_port, dask_port = free_port(), free_port(socket.SOCK_DGRAM), free_port()
    home = tmp_path / "home"
    mapping = {"http://backend:8000": f"http://127.0.0.1:{port}",
               "rig-emulator:9000": f"127.0.0.1:{rig_port}",
               "/var/qftlab": str(home), "0.0.0.0": "127.0.0.1", "--port 8000": f"--port {port}",
               "http://127.0.0.1:8000": f"http://127.0.0.1:{port}",
               "tcp://dask-scheduler:8786": f"tcp://127.0.0.1:{dask_port}", "8786": str(dask_port)}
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
        procs.append(Proc(serve, cwd=tmp_path, env=env))
        procs[-1].wait_line("qftlab serving on", 60)
        assert (home / "engine-token").exists()
        health = _native(_argv(svc["backend"]["healthcheck"]["test"])[1:], mapping)
        health = [sys.executable] + health[1:]
        assert subprocess.run(health, timeout=30).returncode == 0
        emu = _argv(svc["rig-emulator"]["command"])
        emu = _native([a if a != "9000" else str(rig_port) for a in emu], mapping)
        procs.append(Proc(emu, cwd=tmp_path, env=env))
        procs[-1].wait_line("rig-emulator listening on", 60)
        eng = _native(_argv(svc["engine"]["command"]), mapping)
        procs.append(Proc(eng, cwd=tmp_path, env=env))
        procs[-1].wait_line("engine registered as", 60)
        for name, line in (("dask-scheduler", "Scheduler at"),
                           ("dask-worker", "Starting established connection"),
                           ("study-runner", "qftlab study-runner compose-studies")):
            extra = {k: mapping.get(v, v).replace("dask-scheduler:8786", f"127.0.0.1:{dask_port}")
                     for k, v in svc[name].get("environment", {}).items() if k != "QFTLAB_HOME"}
            argv = _native(_argv(svc[name]["command"]), mapping)
            procs.append(Proc(argv, cwd=tmp_path, env={**env, **extra}))
            procs[-1].wait_line(line, 120)
    finally:
        stop_all(reversed(procs), timeout=15)
