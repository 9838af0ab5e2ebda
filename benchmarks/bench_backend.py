"""Backend speed figures (printed, not asserted; targets in docs/backend.md):

1. 100 WebSocket viewers of a live 2 kHz run: sample-to-client latency percentiles (a paced
   sender posting 40-row chunks every 20 ms like the engine; latency = viewer receive time -
   time the chunk holding the row was posted), and the real engine's missed deadlines in a
   realtime run with 0 and with 100 viewers.
2. CSV export of a 40 s run (80 001 rows stored as 2 000 chunks of 40): MB/s, and the same rows
   formatted with Python's repr as a baseline measured in the same run.
3. GET /api/v1/runs latency with 10 000 runs in the database: p50/p95.
4. ``--load``: a lab day (benchmarks/load_backend.py): during a paced run of a real engine, 100
   viewers + 10 concurrent full-CSV downloads + 20 list/detail pollers for ``--seconds`` (default
   60 there), on SQLite and Postgres (``--db``).

    .venv/bin/python benchmarks/bench_backend.py [--viewers 100] [--seconds 10] [--skip-engine]
    .venv/bin/python benchmarks/bench_backend.py --load [--seconds 60] [--db sqlite,postgres]
Targets: WS p95 <= 50 ms with no added missed deadlines; CSV >= 50 MB/s; list p95 <= 20 ms;
load: the run completes with indices, every viewer gets data, /health p99 <= 200 ms, 0 pool
timeouts, 0 5xx.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from rt_engine.core.channels import CHANNEL_NAMES, N_CHANNELS  # noqa: E402

PW = "bench-admin-password"


def free_port(kind=socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def pct(a, q) -> float:
    return float(np.percentile(np.asarray(a), q)) if len(a) else float("nan")


class Backend:
    def __init__(self, home: Path):
        self.home, self.port = home, free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        env = {**os.environ, "QFTLAB_HOME": str(home), "FIRST_ADMIN_PASSWORD": PW, "PYTHONUNBUFFERED": "1"}
        self.env = env
        self.proc = subprocess.Popen([sys.executable, "-m", "qftlab", "serve", "--no-engine",
                                      "--write-engine-token",
                                      "--port", str(self.port), "--home", str(home)], env=env, cwd=home,
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        for line in self.proc.stdout:
            if "qftlab serving on" in line:
                break
        threading.Thread(target=lambda: [None for _ in self.proc.stdout], daemon=True).start()
        self.http = httpx.Client(base_url=self.url + "/api/v1", timeout=60)
        tok = self.http.post("/auth/token", data={"username": "admin", "password": PW}).json()["access_token"]
        self.token = tok
        self.h = {"Authorization": f"Bearer {tok}"}
        self.eh = {"Authorization": f"Bearer {(home / 'engine-token').read_text().strip()}"}

    def stop(self):
        self.proc.terminate()
        self.proc.wait(timeout=20)


# ---------------------------------------------------------------- 1. live viewers
async def viewers(url: str, token: str, run_id: int, n: int, recv_log: list, ready: threading.Event,
                  done: threading.Event):
    from websockets.asyncio.client import connect

    async def one(k):
        async with connect(f"{url}/api/v1/runs/{run_id}/live?token={token}", open_timeout=60,
                           max_size=None) as ws:
            await ws.recv()                                  # status
            if k == n - 1:
                ready.set()
            async for text in ws:
                t = time.monotonic()
                m = json.loads(text)
                if m["type"] == "samples":
                    recv_log.append((m["start"], t))
                elif m["type"] == "end":
                    return

    await asyncio.gather(*(one(k) for k in range(n)))
    done.set()


def sender_headers(be: Backend) -> dict:
    """The fake sender's own engine token (a token is bound to one engine)."""
    if not hasattr(be, "sh"):
        tok = be.http.post("/engines/tokens", headers=be.h, json={"engine_name": "bench-sender"})
        be.sh = {"Authorization": f"Bearer {tok.json()['token']}"}
    return be.sh


def fake_engine_run(be: Backend, seconds: float, chunk=40, dt=5e-4):
    """Claim a queued run and stream it in real time (a chunk every 20 ms, absolute deadlines)."""
    eng_id = be.http.post("/engine/register", headers=sender_headers(be), json={
        "name": "bench-sender", "rigs": [{"name": "bench-rig", "kind": "virtual"}]}).json()["engine_id"]
    rid = be.http.post("/engine/claim", headers=be.sh, json={"engine_id": eng_id}).json()["run_id"]
    n_rows = int(seconds / dt) + 1
    be.http.post(f"/engine/runs/{rid}/start", headers=be.sh,
                 json={"snapshot": {}, "n_steps": n_rows - 1, "channels": list(CHANNEL_NAMES)})
    return eng_id, rid, n_rows


def stream(be: Backend, rid: int, n_rows: int, sent: dict, post_ms: list, chunk=40, dt=5e-4):
    http = httpx.Client(base_url=be.url + "/api/v1", timeout=30)
    data = np.random.default_rng(0).standard_normal((n_rows, N_CHANNELS))
    data[:, 0] = np.arange(n_rows) * dt
    t0 = time.monotonic()
    for start in range(0, n_rows, chunk):
        deadline = t0 + (start + chunk) * dt            # the chunk's last row is "computed" then
        wait = deadline - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        sent[start] = time.monotonic()
        body = data[start:start + chunk].astype("<f8").tobytes()
        r = http.post(f"/engine/runs/{rid}/samples", params={"start": start}, content=body,
                      headers={**be.sh, "Content-Type": "application/octet-stream"})
        post_ms.append((time.monotonic() - sent[start]) * 1e3)
        r.raise_for_status()
    http.post(f"/engine/runs/{rid}/finish", headers=be.sh, json={"state": "completed", "n_samples": n_rows})
    http.close()


def bench_viewers(be: Backend, n_viewers: int, seconds: float):
    # use a private rig so no real engine takes it
    be.http.post("/engine/register", headers=sender_headers(be), json={"name": "bench-sender",
                                                          "rigs": [{"name": "bench-rig", "kind": "virtual"}]})
    rid = be.http.post("/experiments", headers=be.h, json={"rig": "bench-rig", "duration": seconds,
                                                          "priority": 1000}).json()["run_ids"][0]
    eng_id, claimed, n_rows = fake_engine_run(be, seconds)
    assert claimed == rid, (claimed, rid)
    recv, sent, post_ms = [], {}, []
    ready, done = threading.Event(), threading.Event()
    ws_url = be.url.replace("http", "ws")
    th = threading.Thread(target=lambda: asyncio.run(viewers(ws_url, be.token, rid, n_viewers, recv,
                                                             ready, done)),
                          daemon=True)
    th.start()
    if not ready.wait(120):
        raise SystemExit("viewers did not connect")
    stream(be, rid, n_rows, sent, post_ms)
    done.wait(60)
    lat = [(t - sent[(start // 40) * 40]) * 1e3 for start, t in recv if (start // 40) * 40 in sent]
    print(f"[ws] {n_viewers} viewers of a {seconds:g} s 2 kHz run: {len(lat)} messages received "
          f"(expected {n_viewers * len(sent)}); sample-to-client latency ms: p50 {pct(lat, 50):.1f} "
          f"p95 {pct(lat, 95):.1f} p99 {pct(lat, 99):.1f} max {max(lat):.1f} (target p95 <= 50)")
    print(f"[ws] sender POST /samples ms: p50 {pct(post_ms, 50):.1f} p95 {pct(post_ms, 95):.1f} "
          f"max {max(post_ms):.1f}")


def engine_misses(be: Backend, n_viewers: int, seconds: float, engine_proc) -> dict:
    rid = be.http.post("/experiments", headers=be.h, json={"rig": "virtual", "mode": "realtime",
                                                          "duration": seconds, "controller": "clipped-qft"}
                       ).json()["run_ids"][0]
    recv = []
    ready, done = threading.Event(), threading.Event()
    if n_viewers:
        ws_url = be.url.replace("http", "ws")
        threading.Thread(target=lambda: asyncio.run(viewers(ws_url, be.token, rid, n_viewers, recv,
                                                            ready, done)),
                         daemon=True).start()
        ready.wait(120)
    t0 = time.monotonic()
    while True:
        run = be.http.get(f"/runs/{rid}", headers=be.h).json()
        if run["state"] not in ("queued", "running"):
            break
        if time.monotonic() - t0 > 600:
            raise SystemExit("engine run did not finish")
        time.sleep(0.5)
    tel = run.get("telemetry") or {}
    late = {k: v for k, v in (tel.get("lateness") or {}).items() if k != "hist"}
    print(f"[engine] realtime {seconds:g} s run, {n_viewers} viewers: {run['state']} ({run['reason']}); "
          f"missed deadlines {tel.get('missed_deadlines')} of {tel.get('steps')} steps; lateness us {late}")
    return tel


# ---------------------------------------------------------------- 2. CSV
def bench_csv(be: Backend):
    from backend.core.config import Settings
    from backend.core.db import make_engine, make_sessionmaker
    from backend.csv_export import _format_slow
    from backend.models import Experiment, Run, RunSignalChunk

    eng = make_engine(Settings(QFTLAB_HOME=be.home).database_url)
    sm = make_sessionmaker(eng)
    n = 80001
    data = np.random.default_rng(1).standard_normal((n, N_CHANNELS)) * 1e-2
    data[:, 0] = np.arange(n) * 5e-4
    with sm() as s:
        exp = Experiment(name="csv-bench", request={})
        s.add(exp)
        s.flush()
        run = Run(experiment_id=exp.id, state="completed", record="elcentro", controller="clipped-qft",
                  rig="virtual", mode="fast", spec={"dt": 5e-4}, n_steps=n - 1, stored_until=n, n_stored=n)
        s.add(run)
        s.flush()
        s.bulk_insert_mappings(RunSignalChunk, [
            {"run_id": run.id, "start": k, "n": len(data[k:k + 40]),
             "data": data[k:k + 40].astype("<f8").tobytes()}
            for k in range(0, n, 40)])
        s.commit()
        rid = run.id
    best = None
    for _ in range(3):
        t = time.monotonic()
        size = 0
        with be.http.stream("GET", f"/runs/{rid}/signals.csv", headers=be.h) as r:
            for b in r.iter_bytes():
                size += len(b)
        w = time.monotonic() - t
        best = w if best is None or w < best else best
    t = time.monotonic()
    base = sum(len(_format_slow(data[k:k + 8192])) for k in range(0, n, 8192))
    wb = time.monotonic() - t
    from backend.csv_export import format_block

    cpu = {}
    for name, fmt in (("vectorised", format_block), ("repr", _format_slow)):
        t = time.process_time()
        nbytes = sum(len(fmt(data[k:k + 8192])) for k in range(0, n, 8192))
        cpu[name] = nbytes / (time.process_time() - t) / 1e6
    print(f"[csv] formatter alone, per CPU-second of this process: vectorised {cpu['vectorised']:.0f} MB/s, "
          f"repr {cpu['repr']:.0f} MB/s (x{cpu['vectorised'] / cpu['repr']:.1f})")
    print(f"[csv] 40 s run, {n} rows x {N_CHANNELS}: {size / 1e6:.1f} MB in {best:.2f} s = "
          f"{size / best / 1e6:.0f} MB/s over HTTP (best of 3; target >= 50); "
          f"repr baseline (formatting only, same run): {base / wb / 1e6:.0f} MB/s")
    eng.dispose()


# ---------------------------------------------------------------- 3. list runs
def bench_list(be: Backend, n_runs=10_000):
    from backend.core.config import Settings
    from backend.core.db import make_engine, make_sessionmaker
    from backend.models import Experiment, Run

    eng = make_engine(Settings(QFTLAB_HOME=be.home).database_url)
    with make_sessionmaker(eng)() as s:
        exp = Experiment(name="list-bench", request={})
        s.add(exp)
        s.flush()
        ctrls = ["passive-off", "passive-on", "clipped-qft", "model-qft", "uncontrolled"]
        states = ["completed", "failed", "aborted", "cancelled", "queued"]
        spec = {"record": "elcentro", "scale": 0.4, "controller": "clipped-qft", "dt": 5e-4, "rig": "nowhere",
                "law": {"sc": 175.1, "feedback_sign": -1, "coupling": True}, "mode": "fast"}
        s.bulk_insert_mappings(Run, [
            {"experiment_id": exp.id, "state": states[i % 5], "record": "elcentro",
             "controller": ctrls[i % 5],
             "rig": "nowhere", "mode": "fast", "spec": spec, "priority": 0, "hardware": False, "n_steps": 0,
             "step": 0, "progress": 0.0, "stored_until": 0, "n_stored": 0, "abort_requested": False}
            for i in range(n_runs)])
        s.commit()
    eng.dispose()
    for label, params in (("newest page (limit 100)", {}), ("state=completed", {"state": "completed"}),
                          ("controller=model-qft&skip=1000", {"controller": "model-qft", "skip": 1000})):
        lat = []
        for _ in range(120):
            t = time.monotonic()
            r = be.http.get("/runs", headers=be.h, params=params)
            lat.append((time.monotonic() - t) * 1e3)
            r.raise_for_status()
        lat = lat[20:]
        print(f"[list] {r.json()['count']} matching of >= {n_runs} runs, {label}: p50 {pct(lat, 50):.1f} ms "
              f"p95 {pct(lat, 95):.1f} ms (target p95 <= 20)")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--viewers", type=int, default=100)
    ap.add_argument("--seconds", type=float, default=None, help="run duration (default 10; 60 with --load)")
    ap.add_argument("--skip-engine", action="store_true", help="skip the real-engine deadline comparison")
    ap.add_argument("--load", action="store_true", help="only the lab-day load (load_backend.py); "
                    "--seconds is its run's duration (default there 60)")
    ap.add_argument("--db", default="sqlite,postgres", help="with --load: sqlite, postgres or both")
    args = ap.parse_args()
    print(f"load average before: {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    if args.load:
        return main_load(args)
    args.seconds = args.seconds or 10.0
    with tempfile.TemporaryDirectory(prefix="qftlab-bench-") as d:
        home = Path(d)
        be = Backend(home)
        engine_proc = None
        try:
            bench_viewers(be, args.viewers, args.seconds)
            bench_csv(be)
            bench_list(be)
            if not args.skip_engine:
                engine_proc = subprocess.Popen(
                    [sys.executable, "-m", "qftlab", "engine", "--backend", be.url, "--token-file",
                     str(home / "engine-token"), "--name", "bench-engine", "--rig", "virtual",
                     "--work-dir", str(home / "engine")], env=be.env, cwd=home,
                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                engine_misses(be, 0, args.seconds, engine_proc)
                engine_misses(be, args.viewers, args.seconds, engine_proc)
        finally:
            if engine_proc is not None:
                engine_proc.terminate()
                engine_proc.wait(timeout=20)
            be.stop()
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    return 0


def main_load(args) -> int:
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from load_backend import report, run_load

    seconds = args.seconds or 60.0
    for db in [d.strip() for d in args.db.split(",") if d.strip()]:
        with tempfile.TemporaryDirectory(prefix=f"qftlab-load-{db}-") as d:
            report(run_load(Path(d), db, seconds, n_viewers=args.viewers), args.viewers)
        print(f"load average now: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
