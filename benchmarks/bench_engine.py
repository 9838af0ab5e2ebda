"""Engine timing benchmark: paced 2 kHz runs with samples streamed to a local HTTP sink.

1. virtual rig, realtime, N s: missed deadlines, lateness and compute percentiles -- with the
   loop in its own process (the engine's default) and, for comparison in the same run, as a thread
   beside the writer and sender (``--no-thread``: skip that one);
2. rig emulator over loopback UDP, realtime, N s: the same plus round-trip percentiles, with the
   emulator blocking for each command (``--spin-us 0``) and polling around its due time (150).

Baselines measured in the same run: a bare paced loop doing nothing (the machine's own
scheduling jitter; interleaved with the virtual-rig runs in segments of 10 s) and a bare UDP
echo process (the machine's own loopback round trip); the
engine's figures are also printed as ratios to them. Targets: 0 missed deadlines, p99 lateness
<= 50 us, p99 UDP round trip <= 100 us.

    .venv/bin/python benchmarks/bench_engine.py [--seconds 60] [--rt]

``--rt``: the loop pinned to the last CPU under SCHED_FIFO 80, emulator and echo pinned to CPU 0 under
SCHED_FIFO 70 (if permitted).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import numpy as np

TOKEN = "bench"


def _free_port(kind=socket.SOCK_DGRAM) -> int:
    s = socket.socket(socket.AF_INET, kind)
    s.bind(("127.0.0.1", 0))
    p = s.getsockname()[1]
    s.close()
    return p


def sink_main(port: int) -> None:
    """A minimal engine-API sink (own process): accepts everything, counts rows."""
    rows = {"n": 0}

    class H(BaseHTTPRequestHandler):
        def log_message(self, *a):
            pass

        def do_POST(self):
            body = self.rfile.read(int(self.headers.get("Content-Length", 0)))
            ans: dict = {"abort": False, "reason": None}
            if "/samples" in self.path:
                rows["n"] += len(body) // (8 * 21)
                start = int(self.path.split("start=")[1])
                ans["stored_until"] = start + len(body) // (8 * 21)
            out = json.dumps(ans).encode()
            self.send_response(200)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(out)))
            self.end_headers()
            self.wfile.write(out)

    srv = ThreadingHTTPServer(("127.0.0.1", port), H)
    print("sink ready", flush=True)
    srv.serve_forever()


def echo_main(port: int) -> None:
    """A bare UDP echo (own process): the loopback round-trip baseline."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", port))
    print("echo ready", flush=True)
    while True:
        data, addr = s.recvfrom(2048)
        s.sendto(data, addr)


def _spawn(role: str, port: int, cpu: int | None = None, prio: int | None = None) -> subprocess.Popen:
    p = subprocess.Popen([sys.executable, __file__, f"--{role}", str(port)], stdout=subprocess.PIPE,
                         text=True)
    p.stdout.readline()
    _set_rt(p.pid, cpu, prio)
    return p


def _set_rt(pid: int, cpu: int | None, prio: int | None) -> None:
    try:
        if cpu is not None:
            os.sched_setaffinity(pid, {cpu})
        if prio is not None:
            os.sched_setscheduler(pid, os.SCHED_FIFO, os.sched_param(prio))
    except OSError as exc:
        print(f"  (could not set rt for pid {pid}: {exc})")


def pct(a_ns: np.ndarray) -> str:
    a = np.asarray(a_ns, float) / 1e3
    if a.size == 0:
        return "n/a"
    p50, p90, p99, p999 = np.percentile(a, [50, 90, 99, 99.9])
    return f"p50 {p50:.1f}  p90 {p90:.1f}  p99 {p99:.1f}  p99.9 {p999:.1f}  max {a.max():.1f} us"


def baseline_pacing(seconds: float, rt) -> np.ndarray:
    """Lateness of a bare paced loop (same sleep-then-spin pacing, no work) in a thread."""
    import threading

    from rt_engine.engine import apply_rt

    n = int(seconds * 2000)
    late = np.zeros(n, dtype=np.int64)

    def loop():
        apply_rt(rt)
        mono, ts, spin = time.monotonic_ns, 500_000, int(rt.spin_us * 1000)
        t0 = mono() + 2_000_000
        for k in range(n):
            deadline = t0 + k * ts
            wait = deadline - mono()
            if wait > spin:
                time.sleep((wait - spin) * 1e-9)
            while mono() < deadline:
                pass
            late[k] = mono() - deadline

    th = threading.Thread(target=loop)
    th.start()
    th.join()
    return late


def baseline_rtt(port: int, n: int) -> np.ndarray:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.connect(("127.0.0.1", port))
    s.settimeout(1.0)
    out = np.zeros(n, dtype=np.int64)
    msg = bytes(44)
    for i in range(n):
        t = time.monotonic_ns()
        s.send(msg)
        s.recv(2048)
        out[i] = time.monotonic_ns() - t
        time.sleep(0.0004)
    return out


def paced_run(rig, seconds: float, sink_port: int, rt):
    from rt_engine.engine import RunExecutor, prepare_run
    from rt_engine.engine_client import BackendClient, RunUploader

    spec = {"record": "elcentro", "duration": seconds, "mode": "realtime", "rig": rig.name}
    prep = prepare_run(spec, rig)
    client = BackendClient(f"http://127.0.0.1:{sink_port}", TOKEN)
    up = RunUploader(client, 1, 1)
    ex = RunExecutor(prep, rig, tempfile.mkdtemp(prefix="bench-engine-"), uploader=up, rt=rt,
                     write_csv=False)
    t = time.monotonic()
    res = ex.run()
    wall = time.monotonic() - t
    client.close()
    n = ex.telemetry.n
    return res, ex.telemetry, wall, n


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--rt", action="store_true")
    ap.add_argument("--no-thread", action="store_true", help="skip the loop-as-a-thread comparison")
    ap.add_argument("--sink", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--echo", type=int, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.sink:
        sink_main(a.sink)
        return 0
    if a.echo:
        echo_main(a.echo)
        return 0
    if not a.seconds > 0:
        ap.error("--seconds: must be > 0")
    from rt_engine.engine import RtOptions
    from rt_engine.rigs.network import NetworkRig
    from rt_engine.rigs.virtual import VirtualRig
    from rt_engine.safety import Limits

    ncpu = os.cpu_count() or 1
    rt = RtOptions(cpu=ncpu - 1, fifo_priority=80) if a.rt else RtOptions()
    side_cpu, side_prio = (0, 70) if a.rt else (None, None)
    print(f"bench_engine: {a.seconds:g} s per run at 2 kHz, {ncpu} CPUs, rt={'on' if a.rt else 'off'}")
    sink_port = _free_port(socket.SOCK_STREAM)
    procs = [_spawn("sink", sink_port, side_cpu, None)]
    try:
        # The VM's stalls come and go over minutes, so the bare loop and the two loop placements
        # are measured interleaved, in segments of at most 10 s, for the same total time each:
        # all three see the same machine.
        seg = min(10.0, a.seconds)
        n_seg = max(1, round(a.seconds / seg))
        isos = ("process",) if a.no_thread else ("process", "thread")
        acc = {k: {"late": [], "comp": [], "states": set(), "wall": 0.0} for k in isos}
        bls, applied, upload_errors = [], None, 0
        for _ in range(n_seg):
            bls.append(baseline_pacing(seg, rt))
            for iso in isos:
                rti = dataclasses.replace(rt, isolation=iso)
                res, tel, wall, n = paced_run(VirtualRig(), seg, sink_port, rti)
                acc[iso]["late"].append(tel.late_ns[:n].copy())
                acc[iso]["comp"].append(tel.compute_ns[:n].copy())
                acc[iso]["states"].add(res.state.value)
                acc[iso]["wall"] += wall
                applied, upload_errors = res.telemetry["rt"], upload_errors + res.telemetry["upload_errors"]
        bl = np.concatenate(bls)
        print(f"baseline bare paced loop ({n_seg} x {seg:g} s, interleaved): lateness {pct(bl)}; "
              f"missed {int((bl > 500_000).sum())} of {bl.size}")
        p99s = {}
        for iso in isos:
            late, comp = np.concatenate(acc[iso]["late"]), np.concatenate(acc[iso]["comp"])
            missed = int((late > 500_000).sum())
            p99 = p99s[iso] = np.percentile(late, 99) / 1e3
            print(f"virtual rig, streamed, loop in a {iso} ({n_seg} x {seg:g} s runs, interleaved): "
                  f"{'/'.join(sorted(acc[iso]['states']))}, {late.size} steps in {acc[iso]['wall']:.1f} s; "
                  f"missed deadlines {missed}")
            print(f"  lateness {pct(late)}")
            print(f"  compute  {pct(comp)}")
            print(f"  p99 lateness / baseline p99: {p99 / max(np.percentile(bl, 99) / 1e3, 1e-3):.2f}; "
                  f"target p99 <= 50 us: {'met' if p99 <= 50 else 'NOT met'}; "
                  f"0 missed: {'met' if missed == 0 else 'NOT met'}")
        print(f"  rt applied: {applied}; upload errors {upload_errors}")
        if "thread" in p99s:
            ratio = p99s["process"] / max(p99s["thread"], 1e-3)
            print(f"  p99 lateness, loop process / loop thread: {ratio:.2f}")

        echo_port = _free_port()
        procs.append(_spawn("echo", echo_port, side_cpu, side_prio))
        brtt = baseline_rtt(echo_port, 4000)
        print(f"baseline bare UDP echo round trip: {pct(brtt)}")

        for emu_spin in (0, 150):   # the emulator blocking for each command, then polling around it
            emu_port = _free_port()
            cmd = [sys.executable, "-m", "qftlab", "rig-emulator", "--port", str(emu_port),
                   "--watchdog-ms", "5000", "--spin-us", str(emu_spin)]
            emu = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
            procs.append(emu)
            emu.stdout.readline()
            _set_rt(emu.pid, side_cpu, side_prio)
            # no timeout trip here: the point is the round-trip statistics of the whole run
            # the loop polls for the reply (as on a lab PC with a core for the loop)
            rig = NetworkRig("emu", "127.0.0.1", emu_port, limits=Limits(timeout_steps=10**9), spin_us=300)
            res, tel, wall, n = paced_run(rig, a.seconds, sink_port, rt)
            rig.close()
            late = tel.late_ns[:n]
            rtt = tel.rtt_ns[:n]
            rtt = rtt[rtt >= 0]
            missed = int((late > tel.ts_ns).sum())
            c = res.telemetry["counters"]
            print(f"rig emulator over UDP (--spin-us {emu_spin}), streamed: {res.state.value}"
                  f"{'' if res.reason is None else ' (' + res.reason + ')'}, {n} steps in {wall:.1f} s; "
                  f"missed deadlines {missed}; missed replies {c['missed']} "
                  f"(longest run {c['max_consecutive_missed']})")
            print(f"  lateness {pct(late)}")
            print(f"  round trip {pct(rtt)}")
            if rtt.size:
                r99 = np.percentile(rtt, 99) / 1e3
                print(f"  p99 RTT / baseline echo p99: "
                      f"{r99 / max(np.percentile(brtt, 99) / 1e3, 1e-3):.2f}; "
                      f"target p99 RTT <= 100 us: {'met' if r99 <= 100 else 'NOT met'}")
            emu.terminate()   # it prints its counters on stderr
            emu.wait(10)
            procs.remove(emu)
    finally:
        for p in procs:
            p.terminate()
            p.wait(10)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
