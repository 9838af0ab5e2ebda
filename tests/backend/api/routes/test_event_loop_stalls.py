"""Issue 11, finding 2: big requests must not stall the event loop (a real uvicorn server): a
10^6-line CSV record upload blocked the loop 5.9 s and fetching that record's data stalled
/health 2.4-4.5 s. Both are now done in worker threads, block by block; /health is polled
throughout and must stay quick (bounds generous: the machine is shared)."""

from __future__ import annotations

import socket
import threading
import time

import httpx
import numpy as np
import pytest
import uvicorn
from bt_utils import sqlite_db

from backend.main import create_app

N_LINES = 1_000_000


@pytest.fixture
def db(tmp_path):
    yield from sqlite_db(tmp_path)


@pytest.fixture
def server(db):
    settings, engine = db
    settings.MAX_UPLOAD_BYTES = 40_000_000
    app = create_app(settings, engine, announce=lambda m: None)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    srv = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    t = threading.Thread(target=srv.run, daemon=True)
    t.start()
    while not srv.started:
        time.sleep(0.02)
    yield f"http://127.0.0.1:{port}"
    srv.should_exit = True
    t.join(timeout=20)


class HealthProbe:
    """GET /health every 20 ms in a thread; ``worst`` is the slowest answer (s)."""

    def __init__(self, url: str):
        self.url, self.lat, self._stop = url, [], threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        with httpx.Client(base_url=self.url, timeout=60) as c:
            while not self._stop.is_set():
                t = time.monotonic()
                assert c.get("/api/v1/health").status_code == 200
                self.lat.append(time.monotonic() - t)
                time.sleep(0.02)

    def __enter__(self):
        self._t.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._t.join(timeout=60)

    @property
    def worst(self) -> float:
        return max(self.lat)


def _csv() -> bytes:
    t = np.arange(N_LINES) * 0.005
    a = np.sin(t) * 0.1
    return ("time,accel\n" + "\n".join(f"{x:.3f},{y:.6f}" for x, y in zip(t, a, strict=True))).encode()


def test_a_million_line_upload_and_its_data_do_not_stall_the_loop(server):
    http = httpx.Client(base_url=server + "/api/v1", timeout=300)
    tok = http.post("/auth/token", data={"username": "admin", "password": "admin-pass-123"}).json()
    h = {"Authorization": f"Bearer {tok['access_token']}"}
    body = _csv()
    with HealthProbe(server) as probe:
        t = time.monotonic()
        r = http.post("/records", headers=h, files={"file": ("big.csv", body, "text/csv")})
        upload_s = time.monotonic() - t
        time.sleep(0.2)
    assert r.status_code == 201, r.text
    rec = r.json()
    assert rec["npts"] == N_LINES
    print(f"\nupload of {N_LINES} lines: {upload_s:.2f} s; /health worst {probe.worst * 1e3:.0f} ms "
          f"over {len(probe.lat)} polls")
    assert upload_s > 1.0                        # the parse is real work ...
    assert probe.worst < max(1.0, upload_s / 3)  # ... done off the event loop (before: ~ all of it)

    with HealthProbe(server) as probe:
        t = time.monotonic()
        r = http.get(f"/records/{rec['id']}/data", headers=h)
        data_s = time.monotonic() - t
        time.sleep(0.2)
    assert r.status_code == 200
    accel = r.json()["accel_g"]
    assert len(accel) == N_LINES and accel[1] == pytest.approx(np.sin(0.005) * 0.1, abs=1e-6)
    print(f"record data: {data_s:.2f} s; /health worst {probe.worst * 1e3:.0f} ms")
    assert probe.worst < max(1.0, data_s / 2)
