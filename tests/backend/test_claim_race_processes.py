"""Two (here four) engines on one Postgres never claim the same run -- with real processes: a
backend process (``qftlab serve --no-engine``) on a fresh Postgres schema, and four claimer
processes, each an engine with its own engine token and HTTP client, claiming over HTTP at once
until the queue is empty. Every run is claimed exactly once, and every run is claimed."""

from __future__ import annotations

import json
import os
import secrets
import subprocess
import sys

import httpx
import pytest
import sqlalchemy as sa
from support.procs import QFTLAB, Proc, free_port, stop_all

from backend.core.db import make_engine

pytestmark = [pytest.mark.postgres, pytest.mark.slow, pytest.mark.timeout(300)]

ADMIN_PW = "race-admin-pass-123"
N_RUNS = 60
N_CLAIMERS = 4

# One engine: register (its own token, its own HTTP client), say ready, wait for "go" on stdin so
# that all claimers start together, then claim until the queue answers 204.
CLAIMER = r"""
import json, sys, time
import httpx
url, token, name = sys.argv[1:4]
with httpx.Client(base_url=url + "/api/v1/engine", headers={"Authorization": "Bearer " + token},
                  timeout=60) as c:
    r = c.post("/register", json={"name": name, "rigs": [
        {"name": "virtual", "kind": "virtual", "hardware": False, "limits": {}}]})
    r.raise_for_status()
    eid = r.json()["engine_id"]
    print(json.dumps({"ready": eid}), flush=True)
    sys.stdin.readline()
    claims, at = [], []
    while True:
        r = c.post("/claim", json={"engine_id": eid})
        if r.status_code == 204:
            break
        r.raise_for_status()
        claims.append(r.json()["run_id"])
        at.append(time.time())
    print(json.dumps({"engine_id": eid, "claims": claims, "at": at}), flush=True)
"""


def _leftovers(tag: str) -> list[str]:
    ps = subprocess.run(["ps", "-eo", "pid,ppid,args"], capture_output=True, text=True, check=True)
    return [line for line in ps.stdout.splitlines() if tag in line and "ps -eo" not in line]


@pytest.fixture
def backend(pg_schema, tmp_path):
    """A real backend process on a fresh Postgres schema; yields (base url, schema, tag, env).
    ``tag`` is in the argv of every process the test starts, so ps finds any leaked one."""
    url, schema = pg_schema
    tag = f"qftlab-race-{secrets.token_hex(4)}"
    port = free_port()
    env = {**os.environ, "QFTLAB_HOME": str(tmp_path / tag), "FIRST_ADMIN_PASSWORD": ADMIN_PW,
           "SCRYPT_N": "16", "PYTHONUNBUFFERED": "1", "ENGINE_START_TIMEOUT": "600",
           "ENGINE_HEARTBEAT_TIMEOUT": "600",
           "DATABASE_URL": f"{url}?options=-csearch_path%3D{schema}"}
    proc = Proc(QFTLAB + ["serve", "--no-engine", "--host", "127.0.0.1", "--port", str(port),
                          "--home", str(tmp_path / tag)], env=env)
    try:
        proc.wait_line("qftlab serving on", 120)
        yield f"http://127.0.0.1:{port}", schema, tag, env
    finally:
        proc.stop()
    assert proc.returncode is not None
    assert not _leftovers(tag), _leftovers(tag)


def test_engine_processes_racing_over_http_claim_each_run_exactly_once(backend, pg_schema):
    base, schema, tag, env = backend
    api = httpx.Client(base_url=base + "/api/v1", timeout=60)
    r = api.post("/auth/token", data={"username": "admin", "password": ADMIN_PW})
    assert r.status_code == 200, r.text
    api.headers["Authorization"] = f"Bearer {r.json()['access_token']}"
    # the queue: N_RUNS runs with mixed priorities
    queued = []
    for i in range(N_RUNS):
        r = api.post("/experiments", json={"record": "elcentro", "controller": "passive-on", "duration": 0.5,
                                           "priority": i % 7 - 3})
        assert r.status_code == 201, r.text
        queued += r.json()["run_ids"]
    assert len(set(queued)) == N_RUNS
    tokens = []
    for k in range(N_CLAIMERS):
        r = api.post("/engines/tokens", json={"name": f"racer-{k}"})
        assert r.status_code == 201, r.text
        tokens.append(r.json()["token"])

    claimers = [Proc([sys.executable, "-c", CLAIMER, base, tok, f"racer-{k}-{tag}"], env=env, stdin=True,
                     stderr_apart=True) for k, tok in enumerate(tokens)]
    try:
        engine_ids = [json.loads(p.wait_line('"ready"', 60))["ready"] for p in claimers]
        assert len(set(engine_ids)) == N_CLAIMERS          # one engine (and token) per process
        for p in claimers:                                  # go: all at once
            p.write("go\n")
        results = [json.loads(p.wait_line('"claims"', 180)) for p in claimers]
        assert [p.wait(30) for p in claimers] == [0] * N_CLAIMERS
    finally:
        stop_all(claimers)

    claims = [rid for res in results for rid in res["claims"]]
    assert len(claims) == len(set(claims)), "a run was claimed twice"
    assert sorted(claims) == sorted(queued), "not every run was claimed"
    busy = [res for res in results if res["claims"]]
    assert len(busy) >= 2, [len(res["claims"]) for res in results]      # they really raced:
    assert max(res["at"][0] for res in busy) < min(res["at"][-1] for res in busy)   # interleaved

    # the backend's view, and the database's own (the backend process really used this schema)
    owner = {rid: res["engine_id"] for res in results for rid in res["claims"]}
    runs = api.get("/runs", params={"limit": 1000}).json()
    assert runs["count"] == N_RUNS
    assert all(x["state"] == "running" and x["engine_id"] == owner[x["id"]] for x in runs["data"])
    api.close()
    db = make_engine(pg_schema[0], schema=schema)
    try:
        with db.connect() as c:
            rows = c.execute(sa.text("SELECT id, engine_id, state FROM runs")).all()
            n_audit = c.execute(sa.text("SELECT count(*) FROM audit_log WHERE action = 'run.claim'")).scalar()
    finally:
        db.dispose()
    assert {rid: eng for rid, eng, _ in rows} == owner
    assert {state for *_, state in rows} == {"running"}
    assert n_audit == N_RUNS
