"""E-stop latency benchmark: ``POST /api/v1/queue/estop`` -> the paced loop sees it -> rig safe.

Real processes: ``qftlab serve --no-engine`` (the backend), two ``qftlab engine`` processes, each
with a virtual rig and a network rig on its own ``qftlab rig-emulator``:

- ``channel``: the default engine, which keeps the backend's command channel open (the e-stop
  is pushed to it the moment it is issued);
- ``reply``: ``--no-command-channel``, which learns the abort only in the reply to its next
  samples/heartbeat POST (the old path: the baseline, measured in the same run).

Each round queues a 2 kHz realtime run on one rig, waits until it streams, waits a random
0.1-0.8 s more (so the call falls anywhere in the sender's 20 ms period), stamps
``time.monotonic_ns()`` and calls the e-stop, waits for the run to end ``aborted`` and reads
the engine's e-stop telemetry (``telemetry.estop``: the loop's ``monotonic_ns`` when it saw the
word, that step's deadline, when ``safe_stop`` returned; one clock for every process of the
machine), then re-arms. Rounds go round-robin over the four (engine, rig) cases, so the baseline
sees the same load. Printed per case: p50 / p99 / max of call -> loop-seen (ms), of the steps
the loop computed after the call (steps whose deadline fell between the call and the trip),
of loop-seen -> rig safe (steps), and of the HTTP call itself.

Targets: call -> loop-seen <= 20 ms p99; rig safe <= 1 step after the loop saw it.

    .venv/bin/python benchmarks/bench_estop.py [--n 50] [--baseline-every K] [--database-url URL]

``--baseline-every K``: the ``reply`` cases only every K-th round (a shorter bench on a shared
box: 50 channel e-stops per rig and 50/K of the baseline, still interleaved in the same run).
"""

from __future__ import annotations

import argparse
import os
import random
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
from qftlab.proc import die_with_parent  # noqa: E402

PY = [sys.executable, "-m", "qftlab"]
ADMIN_PW = "bench-estop-admin-pw"
CASES = [("channel", "virtual"), ("channel", "emulator"), ("reply", "virtual"), ("reply", "emulator")]


def _free_port(kind=socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Proc:
    """A child process whose output is kept (read on a thread, so a full pipe never blocks it)."""

    def __init__(self, args, env, cwd):
        self.p = subprocess.Popen(PY + args, env=env, cwd=cwd, stdout=subprocess.PIPE,
                                  stderr=subprocess.STDOUT, text=True, preexec_fn=die_with_parent)
        self.lines: list[str] = []
        threading.Thread(target=self._drain, daemon=True).start()

    def _drain(self):
        for line in self.p.stdout:
            self.lines.append(line)

    def wait_line(self, needle: str, timeout: float) -> None:
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            if any(needle in ln for ln in list(self.lines)):
                return
            if self.p.poll() is not None:
                break
            time.sleep(0.05)
        raise SystemExit(f"no {needle!r} from {self.p.args[3:5]}:\n{''.join(self.lines)[-3000:]}")

    def stop(self):
        if self.p.poll() is None:
            self.p.terminate()
            try:
                self.p.wait(15)
            except subprocess.TimeoutExpired:
                self.p.kill()


def _wait(cond, timeout: float, what: str, interval: float = 0.02):
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        v = cond()
        if v:
            return v
        time.sleep(interval)
    raise SystemExit(f"timed out waiting for {what}")


def start_lab(home: Path, database_url: str | None) -> tuple[list[Proc], httpx.Client]:
    port = _free_port()
    env = {**os.environ, "QFTLAB_HOME": str(home), "FIRST_ADMIN_PASSWORD": ADMIN_PW, "PYTHONUNBUFFERED": "1",
           "ENGINE_HEARTBEAT_TIMEOUT": "30"}
    if database_url:
        env["DATABASE_URL"] = database_url
    procs = [Proc(["serve", "--no-engine", "--port", str(port), "--home", str(home)], env, home)]
    procs[0].wait_line("qftlab serving on", 120)
    url = f"http://127.0.0.1:{port}"
    http = httpx.Client(base_url=url + "/api/v1", timeout=30)
    tok = http.post("/auth/token", data={"username": "admin", "password": ADMIN_PW}).json()["access_token"]
    http.headers["Authorization"] = f"Bearer {tok}"
    for engine in ("channel", "reply"):
        rig_port = _free_port(socket.SOCK_DGRAM)
        # a 20 ms watchdog and measurement timeout: five processes share this box with others
        emu = Proc(["rig-emulator", "--port", str(rig_port), "--watchdog-ms", "20", "--rt-priority", "50"],
                   env, home)
        emu.wait_line("rig-emulator listening on", 60)
        token_file = home / f"token-{engine}"
        token_file.write_text(http.post("/engines/tokens", json={"name": engine}).json()["token"])
        rigs = f"{engine}-virtual=virtual,{engine}-emulator=network:127.0.0.1:{rig_port}+timeout_steps=40"
        args = ["engine", "--backend", url, "--token-file", str(token_file), "--name", f"bench-{engine}",
                "--rig", rigs, "--work-dir", str(home / engine)]
        eng = Proc(args + (["--no-command-channel"] if engine == "reply" else []), env, home)
        eng.wait_line("engine registered as", 120)
        if engine == "channel":
            eng.wait_line("command channel connected", 30)
        procs += [emu, eng]
    return procs, http


def one_estop(http: httpx.Client, engine: str, rig: str, duration: float = 4.0) -> dict | None:
    spec = {"record": "elcentro", "controller": "clipped-qft", "dt": 5e-4, "duration": duration,
            "mode": "realtime", "rig": f"{engine}-{rig}"}
    r = http.post("/experiments", json=spec)
    r.raise_for_status()
    run_id = r.json()["run_ids"][0]
    run = _wait(lambda: ((x := http.get(f"/runs/{run_id}").json())["stored_until"] >= 200
                         or x["state"] not in ("queued", "running")) and x, 120, f"run {run_id} to stream")
    if run["state"] not in ("queued", "running"):
        print(f"  run {run_id} on {spec['rig']}: {run['state']} before the e-stop ({run['reason']})",
              flush=True)
        return None
    time.sleep(random.uniform(0.1, 0.8))
    t_call = time.monotonic_ns()
    r = http.post("/queue/estop", json={"reason": "bench"})
    t_ret = time.monotonic_ns()
    r.raise_for_status()
    run = _wait(lambda: (x := http.get(f"/runs/{run_id}").json())["state"] not in ("queued", "running") and x,
                60, f"run {run_id} to end")
    http.post("/queue/arm", json={"reason": "bench round done"}).raise_for_status()
    est = (run.get("telemetry") or {}).get("estop")
    if run["state"] != "aborted" or not est or not est.get("seen_mono_ns"):
        print(f"  run {run_id} on {spec['rig']}: {run['state']} ({run['reason']}): not counted", flush=True)
        return None
    ts = est["ts_ns"]
    out = {"call_to_seen_ms": (est["seen_mono_ns"] - t_call) / 1e6,
           "steps_after_call": max(0, (est["seen_deadline_mono_ns"] - t_call) // ts),
           "seen_to_safe_steps": est["seen_to_safe_steps"], "http_ms": (t_ret - t_call) / 1e6,
           "source": est["source"]}
    # the hops (command channel only): call -> route began -> pushed -> engine heard -> loop saw
    route, pushed, heard = (est.get("backend_route_mono_ns"), est.get("backend_pushed_mono_ns"),
                            est.get("requested_mono_ns"))
    if route and pushed and heard:
        out["hops"] = {"call->route": (route - t_call) / 1e6, "route->pushed": (pushed - route) / 1e6,
                       "pushed->heard": (heard - pushed) / 1e6,
                       "heard->seen": (est["seen_mono_ns"] - heard) / 1e6}
    return out


def _stats(xs) -> str:
    a = np.asarray(xs, dtype=float)
    return f"{np.percentile(a, 50):7.2f} {np.percentile(a, 99):7.2f} {a.max():7.2f}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=50, help="e-stops per case (default 50)")
    ap.add_argument("--baseline-every", type=int, default=1, metavar="K",
                    help="the reply (baseline) cases every K-th round only (default 1: every round)")
    ap.add_argument("--database-url", default=None, help="backend database (default: SQLite in a temp dir)")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="bench-estop-") as tmp:
        procs, http = start_lab(Path(tmp), args.database_url)
        results: dict[tuple, list[dict]] = {c: [] for c in CASES}
        try:
            one_estop(http, "channel", "virtual", 1.0)   # warm-up (first requests, kernels)
            for i in range(args.n):
                line = []
                for case in CASES:
                    if case[0] == "reply" and i % max(1, args.baseline_every):
                        continue
                    got = None
                    for _ in range(3):   # a run that tripped on its own before the e-stop is not counted
                        got = one_estop(http, *case)
                        if got:
                            break
                    if got:
                        results[case].append(got)
                        line.append(f"{case[0]}/{case[1]} {got['call_to_seen_ms']:.1f} ms")
                print(f"round {i + 1}/{args.n}: " + ", ".join(line), flush=True)
        finally:
            http.close()
            for p in reversed(procs):
                p.stop()
    print(f"\nE-stop latency, {args.n} rounds (baseline every {max(1, args.baseline_every)}), "
          f"load {os.getloadavg()[0]:.2f} "
          f"({'SQLite' if not args.database_url else args.database_url.split('@')[-1]})")
    print(f"{'engine':8} {'rig':9} {'n':>3} | {'call->loop-seen ms':^23} | {'steps after the call':^23} | "
          f"{'seen->safe steps':^23} | {'HTTP call ms':^23} | heard by")
    print(f"{'':8} {'':9} {'':>3} | " + " | ".join(["    p50     p99     max"] * 4) + " |")
    for e, r in CASES:
        rs = results[(e, r)]
        if not rs:
            print(f"{e:8} {r:9}   0 | (no e-stop counted)")
            continue
        sources = sorted({x["source"] for x in rs})
        cols = [_stats([x[k] for x in rs]) for k in ("call_to_seen_ms", "steps_after_call",
                                                     "seen_to_safe_steps", "http_ms")]
        print(f"{e:8} {r:9} {len(rs):3} | " + " | ".join(cols) + f" | {', '.join(s or '?' for s in sources)}")
    print("targets: call->loop-seen <= 20 ms p99, rig safe <= 1 step after the loop saw it "
          "(reply = the old path, --no-command-channel)")
    hops = ("call->route", "route->pushed", "pushed->heard", "heard->seen")
    print(f"\nWhere the time goes (command channel, ms): {' | '.join(f'{h:^23}' for h in hops)}")
    print(f"{'':8} {'rig':9} {'n':>3}   " + " | ".join(["    p50     p99     max"] * 4))
    for e, r in CASES:
        hs = [x["hops"] for x in results[(e, r)] if "hops" in x]
        if hs:
            print(f"{e:8} {r:9} {len(hs):3}   " + " | ".join(_stats([h[k] for h in hs]) for k in hops))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
