"""Exports and reports of a long run, in-process on SQLite: seconds and MB per format, beside the
same run's streamed signals.csv (the same-run baseline), and how long a /health request waits
while a .mat export builds (the event loop stays free: exports run in bulk threads).

    python benchmarks/bench_exports.py [seconds-of-run, default 60]
"""

from __future__ import annotations

import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "backend"))

from bt_utils import auth, login, make_test_settings, queue, sqlite_db  # noqa: E402
from fastapi.testclient import TestClient  # noqa: E402

from backend.main import create_app  # noqa: E402
from rt_engine.core.channels import CHANNEL_NAMES, N_CHANNELS  # noqa: E402

API = "/api/v1"


def main(seconds: float = 60.0) -> None:
    n = int(seconds / 5e-4)
    with tempfile.TemporaryDirectory() as tmp:
        settings, engine = next(sqlite_db(Path(tmp)))
        app = create_app(make_test_settings(Path(tmp)), engine, announce=lambda m: None)
        with TestClient(app) as c:
            admin = auth(login(c))
            eng = auth(c.post(f"{API}/engines/tokens", headers=admin, json={"name": "b"}).json()["token"])
            rigs = [{"name": "virtual", "kind": "virtual", "hardware": False, "limits": {}}]
            r = c.post(f"{API}/engine/register", headers=eng, json={"name": "b", "rigs": rigs})
            eid = r.json()["engine_id"]
            queue(c, admin, duration=min(seconds, 600))
            rid = c.post(f"{API}/engine/claim", headers=eng, json={"engine_id": eid}).json()["run_id"]
            c.post(f"{API}/engine/runs/{rid}/start", headers=eng,
                   json={"snapshot": {"dt": 5e-4}, "n_steps": n, "channels": list(CHANNEL_NAMES)})
            rng = np.random.default_rng(1)
            for s in range(0, n, 2000):
                rows = rng.standard_normal((min(2000, n - s), N_CHANNELS))
                c.post(f"{API}/engine/runs/{rid}/samples?start={s}", content=rows.astype("<f8").tobytes(),
                       headers={**eng, "Content-Type": "application/octet-stream"})
            c.post(f"{API}/engine/runs/{rid}/finish", headers=eng,
                   json={"state": "completed", "n_samples": n})
            print(f"run of {seconds:g} s at Ts = 0.5 ms: {n} rows x {N_CHANNELS} channels")
            exports = [(f"export {f}", f"/runs/{rid}/export?format={f}") for f in ("csv", "zip", "mat", "h5")]
            for what, url in [("signals.csv (baseline)", f"/runs/{rid}/signals.csv"), *exports,
                              ("report.html", f"/runs/{rid}/report.html"),
                              ("report.pdf", f"/runs/{rid}/report.pdf")]:
                t0 = time.perf_counter()
                r = c.get(API + url, headers=admin)
                dt = time.perf_counter() - t0
                assert r.status_code == 200, r.text
                print(f"  {what:24s} {dt:6.2f} s  {len(r.content) / 1e6:7.1f} MB")
            waits = []
            done = threading.Event()

            def export():
                c.get(f"{API}/runs/{rid}/export?format=mat", headers=admin)
                done.set()

            th = threading.Thread(target=export)
            th.start()
            while not done.is_set():
                t0 = time.perf_counter()
                c.get(f"{API}/health")
                waits.append(time.perf_counter() - t0)
                time.sleep(0.05)
            th.join()
            print(f"  /health during a .mat export: {len(waits)} requests, "
                  f"median {1e3 * np.median(waits):.0f} ms, max {1e3 * max(waits):.0f} ms")


if __name__ == "__main__":
    main(float(sys.argv[1]) if len(sys.argv) > 1 else 60.0)
