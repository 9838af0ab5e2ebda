"""A large study through the whole service: every case stored, peak memory of each process.

Starts real processes -- the backend (``qftlab serve --no-engine --study-workers 0``, SQLite by
default or ``--db postgres``) and a study runner (``qftlab study-runner``, its own local Dask
cluster) -- posts one study of ``--cases`` cases of 40 s records (three controllers × random
building and damper parameters), waits until it completes and prints:

- wall time from POST to completed, cases per second;
- the cases stored, checked against the case list (``cases.csv``: every index exactly once);
- the peak RSS of the backend, of the runner process and of each Dask worker process (psutil,
  sampled every 0.5 s over the runner's process tree), and the RSS at the start of the study,
  so growth with the number of cases shows.

    .venv/bin/python benchmarks/bench_study_service.py [--cases 10000] [--workers 2] [--db sqlite]
"""

from __future__ import annotations

import argparse
import csv
import io
import os
import secrets
import sys
import tempfile
import threading
import time
from pathlib import Path

import psutil

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_estop import ADMIN_PW, Proc, _free_port, _wait  # noqa: E402

PG_URL = "postgresql://postgres@127.0.0.1:5432/test"
CONTROLLERS = ["passive-on", "clipped-qft", "model-qft"]


def study_spec(n_cases: int, seed: int = 2026) -> dict:
    samples = max(1, -(-n_cases // len(CONTROLLERS)))   # at least n_cases
    return {"name": f"bench {n_cases} cases", "base": {"record": "elcentro", "scale": 0.4, "duration": 40.0},
            "grid": [{"param": "controller", "values": CONTROLLERS}],
            "random": {"samples": samples, "seed": seed, "params": [
                {"param": "structure.k1", "dist": "uniform", "pct": 10},
                {"param": "structure.c1", "dist": "uniform", "pct": 10},
                {"param": "damper.alpha_a", "dist": "uniform", "pct": 20},
                {"param": "damper.c0a", "dist": "uniform", "pct": 20}]}}


class PeakRss(threading.Thread):
    """Samples the RSS of a few processes and of every descendant of ``tree`` (the workers)."""

    def __init__(self, named: dict[str, int], tree: int):
        super().__init__(daemon=True)
        self.named, self.tree = named, tree
        self.peak: dict[str, int] = {}
        self.first: dict[str, int] = {}
        self.stop = threading.Event()

    def _sample(self):
        procs = {k: psutil.Process(pid) for k, pid in self.named.items()}
        try:
            for c in psutil.Process(self.tree).children(recursive=True):
                kind = "resource tracker" if "resource_tracker" in " ".join(c.cmdline()) else "worker"
                procs.setdefault(f"{kind} {c.pid}", c)
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            pass
        for k, p in procs.items():
            try:
                rss = p.memory_info().rss
            except psutil.NoSuchProcess:
                continue
            self.first.setdefault(k, rss)
            self.peak[k] = max(self.peak.get(k, 0), rss)

    def run(self):
        while not self.stop.wait(0.5):
            self._sample()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", type=int, default=10_000)
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--db", choices=("sqlite", "postgres"), default="sqlite")
    ap.add_argument("--priority", default="normal", choices=("idle", "nice", "normal"))
    args = ap.parse_args()
    home = Path(tempfile.mkdtemp(prefix="bench-study-"))
    env = {**os.environ, "QFTLAB_HOME": str(home), "FIRST_ADMIN_PASSWORD": ADMIN_PW, "PYTHONUNBUFFERED": "1"}
    schema = None
    if args.db == "postgres":
        import sqlalchemy as sa
        schema = f"bench_{secrets.token_hex(4)}"
        admin = sa.create_engine(PG_URL.replace("postgresql://", "postgresql+psycopg://"),
                                 isolation_level="AUTOCOMMIT")
        with admin.connect() as c:
            c.execute(sa.text(f'CREATE SCHEMA "{schema}"'))
        env["DATABASE_URL"] = f"{PG_URL}?options=-csearch_path%3D{schema}"
    port = _free_port()
    procs = []
    try:
        backend = Proc(["serve", "--no-engine", "--study-workers", "0", "--port", str(port),
                        "--home", str(home)], env, home)
        procs.append(backend)
        backend.wait_line("qftlab serving on", 180)
        import httpx
        http = httpx.Client(base_url=f"http://127.0.0.1:{port}/api/v1", timeout=120)
        tok = http.post("/auth/token", data={"username": "admin", "password": ADMIN_PW})
        tok = tok.json()["access_token"]
        http.headers["Authorization"] = f"Bearer {tok}"
        token_file = home / "study-token"
        token_file.write_text(http.post("/engines/tokens", json={"name": "studies"}).json()["token"] + "\n")
        r = http.post("/studies", json=study_spec(args.cases))
        r.raise_for_status()
        sid, n = r.json()["id"], r.json()["n_cases"]
        t0 = time.monotonic()
        runner = Proc(["study-runner", "--backend", f"http://127.0.0.1:{port}",
                       "--token-file", str(token_file), "--name", "bench-runner",
                       "--workers", str(args.workers), "--priority", args.priority, "--poll-s", "0.2"],
                      env, home)
        procs.append(runner)
        rss = PeakRss({"backend": backend.p.pid, "runner": runner.p.pid}, runner.p.pid)
        rss.start()
        last = [0.0]

        def done():
            s = http.get(f"/studies/{sid}").json()
            if time.monotonic() - last[0] > 30:
                last[0] = time.monotonic()
                print(f"  {s['n_done']} of {n} done, {s['n_failed']} failed, {time.monotonic() - t0:.0f} s",
                      flush=True)
            return s["state"] in ("completed", "failed", "cancelled") and s

        final = _wait(done, 4 * 3600, "the study to finish", interval=1.0)
        wall = time.monotonic() - t0
        rss.stop.set()
        rows = list(csv.DictReader(io.StringIO(http.get(f"/studies/{sid}/cases.csv").text)))
        idx = sorted(int(row["index"]) for row in rows)
        print(f"study of {n} cases (40 s El Centro at 0.4, {len(CONTROLLERS)} controllers, random "
              f"building and damper), {args.workers} workers at {args.priority} priority, {args.db}; "
              f"{_load()}")
        print(f"  state {final['state']}: {final['n_done']} done ({final['n_failed']} failed) "
              f"in {wall:.0f} s = {final['n_done'] / wall:.1f} cases/s")
        print(f"  cases.csv: {len(rows)} rows, every index exactly once: {idx == list(range(n))}")
        print("  RSS (MiB)       at start    peak")
        for k in sorted(rss.peak):
            print(f"  {k:<16} {rss.first[k] / 2**20:8.0f} {rss.peak[k] / 2**20:8.0f}")
    finally:
        for p in reversed(procs):
            p.stop()
        if schema:
            with admin.connect() as c:
                c.execute(sa.text(f'DROP SCHEMA "{schema}" CASCADE'))


def _load() -> str:
    return "load average " + " ".join(f"{v:.2f}" for v in os.getloadavg())


if __name__ == "__main__":
    main()
