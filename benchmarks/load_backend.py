"""The lab-day load of issue 11 (run by ``bench_backend.py --load``): during a paced realtime run
of a real engine, 100 WebSocket viewers of that run, 10 concurrent full-CSV downloads (of a stored
40 s run, each downloader starting the next as soon as one ends) and 20 list/detail pollers, for
``--seconds``, while /health is polled every 50 ms.

Printed per database: the run's final state and whether it has indices, viewers that got data and
their latency (receive time minus the paced time of the message's last row, above the fastest
message of all: the engine's chunking and clock offset are in that floor), /health p50/p99/max,
the status codes every client saw (5xx, 429/503), pool timeouts in the backend's log, CSV
throughput. Targets: run completed with indices, every viewer gets data, /health p99 <= 200 ms,
0 pool timeouts, 0 5xx.

Viewers, downloaders/pollers and the health poller run in three processes of their own, so the
clients' own Python does not stall one another.
"""

from __future__ import annotations

import asyncio
import json
import multiprocessing as mp
import os
import secrets
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import httpx
import numpy as np

from rt_engine.core.channels import N_CHANNELS

PG_URL = "postgresql://postgres@127.0.0.1:5432/test"
POOL_ERRORS = ("QueuePool limit", "TimeoutError", "database is locked", "Traceback")


def pct(a, q) -> float:
    return float(np.percentile(np.asarray(a), q)) if len(a) else float("nan")


# ---------------------------------------------------------------- the clients (own processes)
def _viewers_proc(ws_url: str, token: str, run_id: int, n: int, dt: float, out, ready, stop):
    from websockets.asyncio.client import connect

    async def one(k, stats):
        got = []
        try:
            async with connect(f"{ws_url}/api/v1/runs/{run_id}/live?token={token}", open_timeout=120,
                               max_size=None, ping_interval=None) as ws:
                await ws.recv()
                ready.put(k)
                async for text in ws:
                    t = time.monotonic()
                    m = json.loads(text)
                    if m["type"] == "samples" and m["data"]:
                        last = m["start"] + (len(m["data"]) - 1) * m["decimation"]
                        got.append(t - last * dt)
                    elif m["type"] == "end":
                        break
        except Exception as exc:  # noqa: BLE001 - reported
            stats["errors"].append(f"{type(exc).__name__}: {exc}"[:200])
            if k == 0:
                print(f"viewer 0: {stats['errors'][-1]}", flush=True)
            ready.put(-1 - k)             # never connected, or dropped: the bench goes on
        stats["per_viewer"].append(got)

    async def main():
        stats = {"per_viewer": [], "errors": []}
        tasks = [asyncio.create_task(one(k, stats)) for k in range(n)]
        while not stop.is_set() and not all(t.done() for t in tasks):
            await asyncio.sleep(0.2)
        await asyncio.wait(tasks, timeout=30)
        for t in tasks:
            t.cancel()
        out.put(stats)

    asyncio.run(main())


def _http_load_proc(url: str, token: str, csv_run: int, live_run: int, n_csv: int, n_poll: int, out,
                    stop):
    h = {"Authorization": f"Bearer {token}"}
    codes: Counter = Counter()
    lock = threading.Lock()
    csv_bytes, csv_done, poll_ms = [0], [0], []

    def count(code):
        with lock:
            codes[code] += 1

    def downloader():
        with httpx.Client(base_url=url, timeout=120, headers=h) as c:
            while not stop.is_set():
                try:
                    with c.stream("GET", f"/api/v1/runs/{csv_run}/signals.csv") as r:
                        count(r.status_code)
                        if r.status_code in (429, 503):
                            time.sleep(float(r.headers.get("Retry-After", 1)))
                            continue
                        for b in r.iter_bytes():
                            with lock:
                                csv_bytes[0] += len(b)
                            if stop.is_set():
                                break
                        else:
                            with lock:
                                csv_done[0] += 1
                except httpx.HTTPError as exc:
                    count(type(exc).__name__)

    def poller(k):
        paths = ["/api/v1/runs", f"/api/v1/runs/{live_run}", "/api/v1/runs?state=running,queued",
                 f"/api/v1/runs/{csv_run}"]
        with httpx.Client(base_url=url, timeout=120, headers=h) as c:
            i = k
            while not stop.is_set():
                t = time.monotonic()
                try:
                    r = c.get(paths[i % len(paths)])
                    count(r.status_code)
                    with lock:
                        poll_ms.append((time.monotonic() - t) * 1e3)
                except httpx.HTTPError as exc:
                    count(type(exc).__name__)
                i += 1
                time.sleep(0.2)

    threads = [threading.Thread(target=downloader, daemon=True) for _ in range(n_csv)]
    threads += [threading.Thread(target=poller, args=(k,), daemon=True) for k in range(n_poll)]
    t0 = time.monotonic()
    for t in threads:
        t.start()
    stop.wait()
    for t in threads:
        t.join(timeout=60)
    out.put({"codes": dict(codes), "csv_mb_s": csv_bytes[0] / (time.monotonic() - t0) / 1e6,
             "csv_done": csv_done[0], "poll_ms": poll_ms})


def _health_proc(url: str, out, stop):
    lat, codes = [], Counter()
    with httpx.Client(base_url=url, timeout=120) as c:
        while not stop.is_set():
            t = time.monotonic()
            try:
                r = c.get("/api/v1/health")
                codes[r.status_code] += 1
            except httpx.HTTPError as exc:
                codes[type(exc).__name__] += 1
            lat.append((time.monotonic() - t) * 1e3)
            time.sleep(max(0.0, 0.05 - (time.monotonic() - t)))
    out.put({"lat": lat, "codes": dict(codes)})


# ---------------------------------------------------------------- the lab
def _seed_csv_run(db_url: str, n=80001) -> int:
    """A completed 40 s run (80 001 rows in chunks of 40) for the downloaders."""
    from backend.core.db import make_engine, make_sessionmaker
    from backend.models import Experiment, Run, RunSignalChunk

    eng = make_engine(db_url)
    data = np.random.default_rng(1).standard_normal((n, N_CHANNELS)) * 1e-2
    data[:, 0] = np.arange(n) * 5e-4
    with make_sessionmaker(eng)() as s:
        exp = Experiment(name="csv-load", request={})
        s.add(exp)
        s.flush()
        run = Run(experiment_id=exp.id, state="completed", record="elcentro", controller="clipped-qft",
                  rig="virtual", mode="fast", spec={"dt": 5e-4}, n_steps=n - 1, stored_until=n, n_stored=n)
        s.add(run)
        s.flush()
        s.bulk_insert_mappings(RunSignalChunk, [
            {"run_id": run.id, "start": k, "n": len(data[k:k + 40]),
             "data": data[k:k + 40].astype("<f8").tobytes()} for k in range(0, n, 40)])
        s.commit()
        rid = run.id
    eng.dispose()
    return rid


def _idle_health(url: str, seconds: float) -> list[float]:
    """/health latencies (ms) every 50 ms with no load: the baseline of this box at this moment."""
    lat = []
    with httpx.Client(base_url=url, timeout=60) as c:
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            t = time.monotonic()
            c.get("/api/v1/health")
            lat.append((time.monotonic() - t) * 1e3)
            time.sleep(0.05)
    return lat


def _exception_lines(log: list[str]) -> list[str]:
    """The distinct exception lines of the backend's log (the last line of each traceback)."""
    import re

    pat = re.compile(r"^[\w.]*(Error|Exception|Timeout)\b")
    return list(dict.fromkeys(x.strip()[:300] for x in log if pat.match(x)))[:8]


class Lab:
    """``qftlab serve --no-engine --write-engine-token`` (SQLite under a temporary home, or a fresh
    Postgres schema) and a real ``qftlab engine`` on the virtual rig."""

    def __init__(self, home: Path, db: str, password: str):
        from bench_backend import free_port

        self.home, self.db, self.port = home, db, free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.schema = None
        env = {**os.environ, "QFTLAB_HOME": str(home), "FIRST_ADMIN_PASSWORD": password,
               "PYTHONUNBUFFERED": "1"}
        if db == "postgres":
            import sqlalchemy as sa

            self.schema = f"bench_{secrets.token_hex(4)}"
            with sa.create_engine(PG_URL.replace("postgresql:", "postgresql+psycopg:"),
                                  isolation_level="AUTOCOMMIT").connect() as c:
                c.execute(sa.text(f'CREATE SCHEMA "{self.schema}"'))
            env["DATABASE_URL"] = f"{PG_URL}?options=-csearch_path%3D{self.schema}"
        self.env = env
        self.log: list[str] = []
        self.proc = subprocess.Popen([sys.executable, "-m", "qftlab", "serve", "--no-engine",
                                      "--write-engine-token", "--port", str(self.port), "--home", str(home)],
                                     env=env, cwd=home, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     text=True)
        for line in self.proc.stdout:
            self.log.append(line)
            if "qftlab serving on" in line:
                break
        threading.Thread(target=lambda: [self.log.append(x) for x in self.proc.stdout], daemon=True).start()
        self.http = httpx.Client(base_url=self.url + "/api/v1", timeout=120)
        tok = self.http.post("/auth/token", data={"username": "admin", "password": password})
        self.token = tok.json()["access_token"]
        self.h = {"Authorization": f"Bearer {self.token}"}
        self.engine = None
        self.codes: Counter = Counter()

    @property
    def db_url(self) -> str:
        from backend.core.config import Settings

        return Settings(QFTLAB_HOME=self.home, DATABASE_URL=self.env.get("DATABASE_URL")).database_url

    def start_engine(self):
        self.engine = subprocess.Popen(
            [sys.executable, "-m", "qftlab", "engine", "--backend", self.url, "--token-file",
             str(self.home / "engine-token"), "--name", "load-engine", "--rig", "virtual",
             "--work-dir", str(self.home / "engine")], env=self.env, cwd=self.home,
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

    def run(self, rid: int) -> dict | None:
        """The run, or None if the backend did not answer 200 (counted in ``self.codes``)."""
        try:
            r = self.http.get(f"/runs/{rid}", headers=self.h)
        except httpx.HTTPError as exc:
            self.codes[type(exc).__name__] += 1
            return None
        self.codes[r.status_code] += 1
        return r.json() if r.status_code == 200 else None

    def stop(self):
        for p in (self.engine, self.proc):
            if p is not None and p.poll() is None:
                p.terminate()
                try:
                    p.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    p.kill()
        if self.schema:
            import sqlalchemy as sa

            with sa.create_engine(PG_URL.replace("postgresql:", "postgresql+psycopg:"),
                                  isolation_level="AUTOCOMMIT").connect() as c:
                c.execute(sa.text(f'DROP SCHEMA "{self.schema}" CASCADE'))


def run_load(home: Path, db: str, seconds: float, n_viewers=100, n_csv=10, n_poll=20,
             password="bench-admin-password") -> dict:
    lab = Lab(home, db, password)
    ctx = mp.get_context("fork")
    try:
        csv_run = _seed_csv_run(lab.db_url)
        baseline = _idle_health(lab.url, 5.0)   # the same server and box, before any load
        dt = 5e-4
        rid = lab.http.post("/experiments", headers=lab.h, json={
            "rig": "virtual", "mode": "realtime", "duration": seconds, "controller": "clipped-qft",
            "dt": dt}).json()["run_ids"][0]
        stop, ready, outs = ctx.Event(), ctx.Queue(), [ctx.Queue() for _ in range(3)]
        procs = [ctx.Process(target=_viewers_proc, args=(lab.url.replace("http", "ws"), lab.token, rid,
                                                         n_viewers, dt, outs[0], ready, stop)),
                 ctx.Process(target=_http_load_proc, args=(lab.url, lab.token, csv_run, rid, n_csv, n_poll,
                                                           outs[1], stop)),
                 ctx.Process(target=_health_proc, args=(lab.url, outs[2], stop))]
        procs[0].start()
        t_conn = time.monotonic()
        connected = [ready.get(timeout=300) for _ in range(n_viewers)]
        print(f"[load:{db}] {sum(k >= 0 for k in connected)} of {n_viewers} viewers connected in "
              f"{time.monotonic() - t_conn:.1f} s", flush=True)
        procs[1].start()
        procs[2].start()
        lab.start_engine()            # the run starts under the whole load
        t0 = time.monotonic()
        run = None
        while True:
            run = lab.run(rid) or run
            if run is not None and run["state"] not in ("queued", "running"):
                break
            if time.monotonic() - t0 > seconds + 600:
                break
            time.sleep(1.0)
        wall = time.monotonic() - t0
        stop.set()
        viewers, http_load, health = (q.get(timeout=120) for q in outs)
        for p in procs:
            p.join(timeout=30)
        ind = lab.http.get(f"/runs/{rid}/indices", headers=lab.h)
        log = "".join(lab.log)
        run = lab.run(rid) or run
        return {"db": db, "run": run, "indices": ind.status_code == 200, "wall_s": wall, "main": lab.codes,
                "baseline": baseline,
                "viewers": viewers, "http": http_load, "health": health,
                "pool_timeouts": log.count("QueuePool limit"),
                "log_errors": {k: log.count(k) for k in POOL_ERRORS},
                "log_tail": _exception_lines(lab.log)}
    finally:
        lab.stop()


def report(res: dict, n_viewers: int) -> None:
    db, run = res["db"], res["run"]
    tel = run.get("telemetry") or {}
    print(f"[load:{db}] run {run['id']}: {run['state']} ({run['reason']}); indices stored: {res['indices']}; "
          f"{run['stored_until']} rows stored of {run['n_steps'] + 1}; missed deadlines "
          f"{tel.get('missed_deadlines')} of {tel.get('steps')}; wall {res['wall_s']:.0f} s")
    per = res["viewers"]["per_viewer"]
    with_data = sum(1 for g in per if g)
    offs = [x for g in per for x in g]
    floor = min(offs) if offs else 0.0
    lat = [(x - floor) * 1e3 for x in offs]
    print(f"[load:{db}] viewers with data: {with_data} of {n_viewers} ({len(offs)} messages; errors "
          f"{res['viewers']['errors'][:3]}); latency above the fastest message ms: p50 {pct(lat, 50):.0f} "
          f"p95 {pct(lat, 95):.0f} p99 {pct(lat, 99):.0f} max {max(lat) if lat else float('nan'):.0f}")
    hl = res["health"]["lat"]
    print(f"[load:{db}] /health: {len(hl)} polls, ms p50 {pct(hl, 50):.0f} p99 {pct(hl, 99):.0f} "
          f"max {max(hl) if hl else float('nan'):.0f} (target p99 <= 200); codes {res['health']['codes']}; "
          f"baseline without load: p50 {pct(res['baseline'], 50):.0f} p99 {pct(res['baseline'], 99):.0f} "
          f"max {max(res['baseline']):.0f}; box load average {os.getloadavg()[0]:.1f}")
    codes = Counter(res["http"]["codes"])
    codes.update(res["health"]["codes"])
    codes.update(res["main"])
    n5xx = sum(v for k, v in codes.items() if isinstance(k, int) and k >= 500)
    pm = res["http"]["poll_ms"]
    print(f"[load:{db}] pollers ms p50 {pct(pm, 50):.0f} p95 {pct(pm, 95):.0f}; "
          f"CSV {res['http']['csv_mb_s']:.1f} MB/s over {res['http']['csv_done']} whole downloads; "
          f"status codes {dict(codes)}; 5xx {n5xx}; "
          f"pool timeouts {res['pool_timeouts']} (log: {res['log_errors']})")
    for line in res["log_tail"]:
        print(f"[load:{db}]   backend log: {line.rstrip()[:300]}")
