"""Emulator demo benchmark: N paced runs through the real engine against a real rig emulator.

The layout is the one ``qftlab serve`` (``make run``) and docker-compose.yml start: one
``qftlab rig-emulator`` process (the demo's emulator options) and the engine's demo network rig
(``qftlab.commands.serve.demo_rig_arg``), at default priorities.

- ``--layout engine`` (default): ``qftlab engine --run spec.json --rig <demo rig>`` per run, the
  same emulator process for all runs (as serve keeps one);
- ``--layout serve``: a real ``qftlab serve`` (backend, engine, emulator children), each run
  queued through the REST API and its telemetry read back from ``GET /runs/{id}``.

Printed per run: state, reason, missed replies (and the longest run of them), missed deadlines,
the pacing mode and measurement timeout the telemetry states; then completions / trips and the
missed-reply statistics over all runs. Baseline, measured in the same run before and after: a bare
Python UDP echo process pinged at 2 kHz for ``--baseline-s`` s (replies later than the engine's
reply window, 0.8 Ts): what this host does to a default-priority process without any of qftlab.

    .venv/bin/python benchmarks/bench_emulator.py [--runs 100] [--seconds 30] [--layout engine|serve]

100 x 30 s is 50 min; on a shared box run fewer (``--runs 20``) or shorter (``--seconds 5``).
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
PY = [sys.executable, "-m", "qftlab"]
ADMIN_PW = "bench-emulator-admin-pw"


def _free_port(kind=socket.SOCK_DGRAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def baseline_echo(seconds: float, window_ns: int = 400_000) -> dict:
    """Ping a bare echo process at 2 kHz (absolute deadlines, sleep then spin, like the engine's
    shared-desktop pacing): how many replies miss the reply window, and the longest run of them."""
    port = _free_port()
    echo = Path(__file__).with_name("bench_engine.py")   # its bare echo process
    p = subprocess.Popen([sys.executable, str(echo), "--echo", str(port)], stdout=subprocess.PIPE, text=True)
    try:
        p.stdout.readline()
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.connect(("127.0.0.1", port))
        s.setblocking(False)
        import select

        n = int(seconds * 2000)
        miss, run, longest = 0, 0, 0
        mono = time.monotonic_ns
        t0 = mono() + 2_000_000
        for k in range(n):
            deadline = t0 + k * 500_000
            wait = deadline - mono()
            if wait > 200_000:
                time.sleep((wait - 200_000) * 1e-9)
            while mono() < deadline:
                pass
            msg = k.to_bytes(8, "little")
            s.send(msg)
            until = mono() + window_ns
            got = False
            while True:
                left = until - mono()
                if left <= 0:
                    break
                r, _, _ = select.select((s,), (), (), left / 1e9)
                if not r:
                    break
                try:
                    while True:
                        if s.recv(64) == msg:
                            got = True
                except BlockingIOError:
                    pass
                if got:
                    break
            if got:
                run = 0
            else:
                miss, run = miss + 1, run + 1
                longest = max(longest, run)
        s.close()
        return {"steps": n, "missed": miss, "longest": longest}
    finally:
        p.terminate()
        p.wait(10)


def _spec(seconds: float) -> dict:
    return {"record": "elcentro", "duration": seconds, "mode": "realtime", "rig": "emulator",
            "controller": "clipped-qft"}


def _summary(tel: dict, state: str, reason: str | None) -> dict:
    c = tel.get("counters") or {}
    lat = tel.get("lateness") or {}
    return {"state": state, "reason": reason, "sent": c.get("sent", 0), "missed": c.get("missed", 0),
            "longest": c.get("max_consecutive_missed", 0), "late": tel.get("missed_deadlines"),
            "p999_us": lat.get("p99.9_us"), "pacing": tel.get("pacing", "?"),
            "timeout_ms": tel.get("measurement_timeout_ms", "?")}


class EngineLayout:
    """One emulator process as serve starts it; ``qftlab engine --run`` per run."""

    def __init__(self, work: Path):
        from qftlab.commands.serve import demo_emulator_args, demo_rig_arg

        self.work = work
        self.port = _free_port()
        self.emu = subprocess.Popen(PY + demo_emulator_args(self.port), stdout=subprocess.PIPE,
                                    stderr=subprocess.DEVNULL, text=True)
        line = self.emu.stdout.readline()
        print(f"  emulator: {line.strip()}")
        self.rig = demo_rig_arg(self.port)

    def run(self, i: int, seconds: float) -> dict:
        spec = self.work / "spec.json"
        spec.write_text(json.dumps(_spec(seconds)))
        out = self.work / f"run-{i}"
        r = subprocess.run(PY + ["engine", "--run", str(spec), "--rig", self.rig, "--out", str(out),
                                 "--no-csv"], capture_output=True, text=True, timeout=seconds * 4 + 120)
        try:
            tel = json.loads((out / "telemetry.json").read_text())
            res = json.loads((out / "result.json").read_text())
        except OSError:
            return {"state": "error", "reason": (r.stderr or r.stdout).strip()[-300:]}
        return _summary(tel, res["state"], res["reason"])

    def close(self):
        self.emu.terminate()
        self.emu.wait(10)


class ServeLayout:
    """A real ``qftlab serve``; runs queued through the REST API."""

    def __init__(self, work: Path):
        from qftlab.client import Client

        self.port = _free_port(socket.SOCK_STREAM)
        env = {k: v for k, v in os.environ.items() if k not in ("DATABASE_URL",)}
        env.update(QFTLAB_HOME=str(work / "home"), FIRST_ADMIN_PASSWORD=ADMIN_PW, PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen(PY + ["serve", "--port", str(self.port)], cwd=work, env=env,
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        t0 = time.monotonic()
        while time.monotonic() - t0 < 180:
            line = self.proc.stdout.readline()
            if not line and self.proc.poll() is not None:
                raise SystemExit("qftlab serve exited before its engine registered")
            if "engine registered as" in line:
                break
        self._drain()
        self.client = Client(f"http://127.0.0.1:{self.port}", username="admin", password=ADMIN_PW)

    def _drain(self):
        import threading

        threading.Thread(target=lambda: [None for _ in self.proc.stdout], daemon=True).start()

    def run(self, i: int, seconds: float) -> dict:
        (rid,) = self.client.submit(_spec(seconds))
        run = self.client.wait(rid, timeout=seconds * 4 + 300, poll=1.0)
        return _summary(run.get("telemetry") or {}, run["state"], run.get("reason"))

    def close(self):
        self.client.close()
        self.proc.terminate()
        self.proc.wait(30)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=100)
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--layout", choices=("engine", "serve"), default="engine")
    ap.add_argument("--baseline-s", type=float, default=10.0, help="bare echo baseline, s (before and after)")
    a = ap.parse_args()
    if a.runs < 1 or not a.seconds > 0:
        ap.error("--runs >= 1 and --seconds > 0")
    load0 = os.getloadavg()[0]
    print(f"bench_emulator: {a.runs} x {a.seconds:g} s runs, layout {a.layout}, {os.cpu_count()} CPUs, "
          f"load {load0:.2f}")
    bl = [baseline_echo(a.baseline_s)] if a.baseline_s > 0 else []
    work = Path(tempfile.mkdtemp(prefix="bench-emulator-"))
    layout = (ServeLayout if a.layout == "serve" else EngineLayout)(work)
    results = []
    t_start = time.monotonic()
    try:
        for i in range(a.runs):
            r = layout.run(i, a.seconds)
            results.append(r)
            print(f"  run {i + 1:3d}: {r['state']}"
                  f"{'' if not r.get('reason') else ' (' + str(r['reason'])[:90] + ')'}; "
                  f"missed replies {r.get('missed', '?')} of {r.get('sent', '?')} "
                  f"(longest {r.get('longest', '?')}), late steps {r.get('late', '?')}, "
                  f"p99.9 lateness {r.get('p999_us', '?')} us; pacing {r.get('pacing', '?')}, "
                  f"timeout {r.get('timeout_ms', '?')} ms; load {os.getloadavg()[0]:.2f}", flush=True)
    finally:
        layout.close()
    if a.baseline_s > 0:
        bl.append(baseline_echo(a.baseline_s))
    wall = time.monotonic() - t_start
    done = sum(r["state"] == "completed" for r in results)
    trips = [r for r in results if r["state"] != "completed"]
    sent = np.array([r.get("sent", 0) for r in results], float)
    missed = np.array([r.get("missed", 0) for r in results], float)
    longest = np.array([r.get("longest", 0) for r in results], float)
    frac = np.divide(missed, sent, out=np.zeros_like(missed), where=sent > 0) * 100
    print(f"completed {done} of {len(results)} ({wall / 60:.1f} min); tripped/failed {len(trips)}: "
          + ("; ".join(sorted({str(r['reason'])[:60] for r in trips})) or "none"))
    print(f"missed replies per run: median {np.median(frac):.3f} %, max {frac.max():.3f} %, "
          f"total {int(missed.sum())} of {int(sent.sum())}; longest run of missed replies: median "
          f"{np.median(longest):.0f}, max {longest.max():.0f} steps")
    for j, b in enumerate(bl):
        print(f"baseline bare UDP echo at 2 kHz ({'before' if j == 0 else 'after'}, {a.baseline_s:g} s): "
              f"missed {b['missed']} of {b['steps']} ({100 * b['missed'] / b['steps']:.3f} %), longest run "
              f"{b['longest']}")
    print(f"target >= 99 % completed: {'met' if done >= 0.99 * len(results) else 'NOT met'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
