"""Engine timing benchmark: paced 2 kHz runs, the engine's loop against a bare loop in the same minute.

1. Pacing: the engine's realtime loop (virtual rig, loop process, samples streamed to a local HTTP
   sink in its own process) and a bare Python loop doing nothing but wait for each deadline (in a
   forked process with the same real-time settings), measured interleaved in segments of 10 s, for
   each pacing mode: ``spin`` (busy-wait each whole step: the default when the loop is pinned,
   ``--rt``) and ``sleep-spin`` (sleep, then spin the last 200 us: the default on a shared CPU).
   Reported for both: late steps (> 0.5 ms), p99.9 and max lateness, and the engine loop's page
   faults and context switches. Targets: no more late steps than the bare loop, p99.9 within 2x.
2. Rig emulator over loopback UDP, realtime: the same plus round-trip percentiles, with the
   emulator blocking for each command (``--spin-us 0``) and polling around its due time (150);
   baseline: a bare UDP echo process.

    .venv/bin/python benchmarks/bench_engine.py [--seconds 60] [--rt | --no-rt] [--pacing spin|sleep-spin]
        [--no-emulator]

Priorities as ``qftlab engine``'s: SCHED_FIFO 80 for the loop where permitted; ``--rt`` also pins it
to the last CPU (and the emulator / echo to CPU 0 under SCHED_FIFO 70); ``--no-rt``: neither.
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


def bare_loop(seconds: float, rt) -> tuple[np.ndarray, dict]:
    """Lateness of a bare paced loop (no work; the engine's pacing ``rt.pacing``, resolved as the
    engine does) in a forked process with the same real-time settings as the engine's loop."""
    from rt_engine.engine.executor import apply_rt, resolve_pacing
    from rt_engine.engine.loop_process import run_forked

    n = int(seconds * 2000)
    late = np.zeros(n, dtype=np.int64)
    info: dict = {}

    def loop():
        import gc

        info["rt"] = apply_rt(rt)
        info["pacing"] = pacing = resolve_pacing(rt, info["rt"])
        late.fill(0)
        gc.collect()
        gc.disable()
        # the engine loop's waiting (RunExecutor._loop) without its work, on purpose
        mono, ts, spin, sleep = time.monotonic_ns, 500_000, int(rt.spin_us * 1000), time.sleep
        busy = pacing == "spin"
        deadline = mono() + 2_000_000 - ts
        for k in range(n):
            deadline += ts
            if not busy:
                wait = deadline - mono()
                if wait > spin:
                    sleep((wait - spin) * 1e-9)
            now = mono()
            while now < deadline:
                now = mono()
            late[k] = now - deadline

    out, status = run_forked(loop, lambda: (late, info))
    if out is None:
        raise RuntimeError(f"bare loop process: {status}")
    return out


def _tail(late: np.ndarray) -> dict:
    a = np.asarray(late, float) / 1e3
    return {"late": int((a > 500).sum()), "n": a.size, "p99": float(np.percentile(a, 99)),
            "p999": float(np.percentile(a, 99.9)), "max": float(a.max())}


def _tail_text(t: dict) -> str:
    return (f"late steps (> 0.5 ms) {t['late']} of {t['n']}; lateness p99 {t['p99']:.1f}, "
            f"p99.9 {t['p999']:.1f}, max {t['max']:.0f} us")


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
    from rt_engine.engine.backend_client import BackendClient, RunUploader
    from rt_engine.engine.executor import RunExecutor, prepare_run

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
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--rt", action="store_true", help="pin the loop to the last CPU (pacing spin by default)")
    g.add_argument("--no-rt", action="store_true", help="no SCHED_FIFO, no pinning")
    ap.add_argument("--pacing", choices=("spin", "sleep-spin"), help="only this pacing (default: both)")
    ap.add_argument("--no-emulator", action="store_true", help="skip the rig emulator runs")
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
    from rt_engine.core.safety import Limits
    from rt_engine.engine.executor import RtOptions
    from rt_engine.rigs.network import NetworkRig
    from rt_engine.rigs.virtual import VirtualRig

    ncpu = os.cpu_count() or 1
    if a.no_rt:
        rt = RtOptions()
    elif a.rt:
        rt = RtOptions(cpu=ncpu - 1, fifo_priority=80)
    else:
        rt = RtOptions(fifo_priority=80)
    side_cpu, side_prio = (0, 70) if a.rt else (None, None)
    pacings = [a.pacing] if a.pacing else ["spin", "sleep-spin"]
    print(f"bench_engine: {a.seconds:g} s per variant at 2 kHz, {ncpu} CPUs, "
          f"rt={'pinned' if a.rt else 'off' if a.no_rt else 'fifo'}, load {os.getloadavg()[0]:.2f}")
    sink_port = _free_port(socket.SOCK_STREAM)
    procs = [_spawn("sink", sink_port, side_cpu, None)]
    try:
        # The VM's stalls come and go over minutes, so the bare loop and the engine's loop are
        # measured interleaved, in segments of at most 10 s, for the same total time each: both
        # see the same machine.
        seg = min(10.0, a.seconds)
        n_seg = max(1, round(a.seconds / seg))
        acc = {p: {"bare": [], "eng": [], "comp": [], "states": set(), "usage": [], "applied": None}
               for p in pacings}
        upload_errors = 0
        for _ in range(n_seg):
            for p in pacings:
                rtp = dataclasses.replace(rt, pacing=p)
                bl, info = bare_loop(seg, rtp)
                acc[p]["bare"].append(bl)
                res, tel, wall, n = paced_run(VirtualRig(), seg, sink_port, rtp)
                acc[p]["eng"].append(tel.late_ns[:n].copy())
                acc[p]["comp"].append(tel.compute_ns[:n].copy())
                acc[p]["states"].add(res.state.value)
                acc[p]["usage"].append(res.telemetry.get("loop_usage") or {})
                acc[p]["applied"] = (res.telemetry["rt"], res.telemetry["pacing"], info["pacing"])
                upload_errors += res.telemetry["upload_errors"]
        for p in pacings:
            b, e = _tail(np.concatenate(acc[p]["bare"])), _tail(np.concatenate(acc[p]["eng"]))
            comp = np.concatenate(acc[p]["comp"])
            applied, ran, bare_ran = acc[p]["applied"]
            usage = {k: sum(u.get(k, 0) for u in acc[p]["usage"]) for k in
                     ("minor_faults", "major_faults", "voluntary_switches", "involuntary_switches")}
            print(f"pacing {p} (engine ran {ran}, bare loop {bare_ran}; rt {applied}), {n_seg} x {seg:g} s "
                  f"interleaved:")
            print(f"  bare loop:   {_tail_text(b)}")
            print(f"  engine loop: {_tail_text(e)}  [{'/'.join(sorted(acc[p]['states']))}, streamed]")
            print(f"  engine loop compute {pct(comp)}")
            print(f"  engine loop process during the runs: {usage}")
            ratio = e["p999"] / max(b["p999"], 1e-3)
            print(f"  target late steps <= bare ({e['late']} vs {b['late']}): "
                  f"{'met' if e['late'] <= b['late'] else 'NOT met'}; p99.9 within 2x of bare "
                  f"({ratio:.2f}x): {'met' if ratio <= 2 else 'NOT met'}")
        print(f"  upload errors {upload_errors}")
        if a.no_emulator:
            return 0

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
