"""Studies: per-case cost against the bare kernel, 1 vs 2 Dask workers, peak RSS, ns/step.

Prints, in one run (with the load average, since this box is shared):

1. the compiled whole-run kernel in ns/step per controller (``Stepper.run`` into a preallocated
   buffer, CPU time of the thread, best of ``--repeat``), against the 180 ns/step target;
2. per-case cost in one process, side by side on the same cases: the bare kernel (``Stepper``
   + ``run``) vs ``CaseRunner.run`` (parameter resolution and checks, the reduced kernel,
   indices, envelope), CPU time; with a damper-only random axis (the uncontrolled reference is
   shared) and with a building axis (each case needs its own reference run);
3. the same study on a local Dask cluster of 1 and of 2 workers (``BatchScheduler``, results
   collected as a sink would): wall time, cases/s, the ratio; and the peak RSS of this process
   (the runner side) and of each worker.

4. with ``--paced S``: a paced 2 kHz virtual run (``bench_engine``'s, the engine's loop with its
   real-time settings, samples streamed to a sink process) alone, beside a study on a local
   cluster whose workers run at ``nice`` (nice 19, the study runner's default) and at ``normal``
   priority (``--paced-priorities``; ``idle`` = SCHED_IDLE too), interleaved in 10 s segments for
   S s each: late steps (> 0.5 ms), the lateness tail of each, and the study cases done meanwhile.

    .venv/bin/python benchmarks/bench_study.py [--cases 200] [--repeat 5] [--duration 40]
    .venv/bin/python benchmarks/bench_study.py --paced 30 [--paced-workers 2]   # section 4 only

Figures for 10 000 cases are extrapolated from these (printed as such), not measured.
"""

from __future__ import annotations

import argparse
import os
import resource
import time

import numpy as np


def _load() -> str:
    return "load average " + " ".join(f"{v:.2f}" for v in os.getloadavg())


def kernel_ns_per_step(repeat: int) -> dict:
    from rt_engine.core.channels import N_CHANNELS
    from rt_engine.core.hybrid import Stepper
    from rt_engine.core.model.ground_motion import load_record
    from rt_engine.core.params import SimulationParams

    ag = load_record("elcentro", 0.4).resample(5e-4)
    out = np.empty((ag.size, N_CHANNELS))
    res = {}
    for c in ("uncontrolled", "passive-off", "passive-on", "clipped-qft", "model-qft"):
        p = SimulationParams(controller=c)
        best = 1e9
        for _ in range(repeat + 1):
            st = Stepper(p, ag)
            t0 = time.thread_time()
            st.run(out[1:])
            best = min(best, time.thread_time() - t0)
        res[c] = best / (ag.size - 1) * 1e9
    return res


def per_case(spec: dict, n: int) -> tuple[float, float, float, float]:
    """(bare kernel, CaseRunner, of which the tracking delay, the reduced kernel alone) s/case, CPU
    time, on the same cases."""
    from rt_engine.core.channels import N_CHANNELS
    from rt_engine.core.hybrid import Stepper
    from rt_engine.core.indices import time_delay
    from rt_engine.core.study import CaseRunner, resolve_case

    cr = CaseRunner(spec)
    cr.run(0)
    bare = full = delay = reduced = 0.0
    out = None
    for i in range(1, n + 1):
        case = resolve_case(cr.spec, i)
        p = cr.params_of(case)
        ag = cr.ground(case, p)
        if out is None or out.shape[0] != ag.size:
            out = np.empty((ag.size, N_CHANNELS))
        t0 = time.thread_time()
        st = Stepper(p, ag)
        out[0] = st.initial_row
        st.run(out[1:])
        t1 = time.thread_time()
        cr.run(case.index)
        t2 = time.thread_time()
        time_delay(cr._buf[0][:ag.size], cr._buf[1][:ag.size], p.dt)
        t3 = time.thread_time()
        cr._reduce(p, ag)
        t4 = time.thread_time()
        bare += t1 - t0
        full += t2 - t1
        delay += t3 - t2
        reduced += t4 - t3
    return bare / n, full / n, delay / n, reduced / n


_PLAIN = """
import sys, time, numpy as np
from rt_engine.core.params import SimulationParams
from rt_engine.core.hybrid import Stepper
from rt_engine.core.model.ground_motion import load_record
ag = load_record("elcentro", 0.4).resample(5e-4); p = SimulationParams(controller="clipped-qft")
out = np.empty((ag.size, 21)); Stepper(p, ag).run(out[1:])
t0 = time.monotonic(); n = 0
while time.monotonic() - t0 < float(sys.argv[1]):
    Stepper(p, ag).run(out[1:]); n += 1
print(n / (time.monotonic() - t0))
"""


def plain_processes(k: int, seconds: float = 8.0) -> float:
    """Kernel runs per second of ``k`` plain processes looping at once: what this box gives now."""
    import subprocess
    import sys

    procs = [subprocess.Popen([sys.executable, "-c", _PLAIN, str(seconds)], stdout=subprocess.PIPE, text=True)
             for _ in range(k)]
    return sum(float(p.communicate()[0]) for p in procs)


def on_dask(spec: dict, workers: int) -> dict:
    from rt_engine.core.study import parse_study
    from rt_engine.studies import tasks
    from rt_engine.studies.cluster import connect
    from rt_engine.studies.runner import BatchScheduler

    cl = connect(None, workers)
    try:
        cl.client.run(tasks.warm)
        cpu0 = sum(v["cpu_s"] for v in cl.client.run(tasks.worker_info).values())
        n = parse_study(spec).n_cases
        got = []
        out = BatchScheduler(cl).run(spec, list(range(n)), got.extend)
        info = cl.client.run(tasks.worker_info).values()
        rss = [v["max_rss"] for v in info]
        cpu = sum(v["cpu_s"] for v in info) - cpu0
    finally:
        cl.close()
    assert len(got) == n
    return {"n": n, "wall_s": out.wall_s, "cases_per_s": n / out.wall_s, "worker_rss": rss,
            "worker_cpu_per_case": cpu / n}


def paced_beside(seconds: float, workers: int, priorities: tuple[str, ...]) -> None:
    """Section 4 (module docstring)."""
    import socket
    import sys
    import threading

    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    import bench_engine as be

    from rt_engine.engine.executor import RtOptions
    from rt_engine.rigs.virtual import VirtualRig
    from rt_engine.studies import tasks
    from rt_engine.studies.cluster import connect
    from rt_engine.studies.runner import BatchScheduler

    rt = RtOptions(fifo_priority=80)               # as `qftlab engine` (SCHED_FIFO where permitted)
    port = be._free_port(socket.SOCK_STREAM)
    sink = be._spawn("sink", port)
    spec = {"base": {"record": "elcentro", "scale": 0.4, "controller": "clipped-qft"},
            "random": {"samples": 5000, "seed": 3, "params": [{"param": "damper.alpha_a", "dist": "uniform",
                                                               "pct": 20}]}}
    clusters = {p: connect(None, workers, priority=p) for p in priorities}
    for cl in clusters.values():
        cl.client.run(tasks.warm, cl.priority)
    seg = min(10.0, seconds)
    n_seg = max(1, round(seconds / seg))
    acc: dict = {k: [] for k in ("alone", *priorities)}
    done = dict.fromkeys(acc, 0)
    print(f"4. paced 2 kHz virtual run beside a study ({workers} workers), {n_seg} x {seg:g} s interleaved, "
          f"{_load()}")
    try:
        for _ in range(n_seg):
            for cond in acc:
                stop = threading.Event()
                th = None
                if cond != "alone":
                    def study(cl=clusters[cond], cond=cond, stop=stop):
                        def sink_(rs):
                            done[cond] += len(rs)
                        BatchScheduler(cl).run(spec, list(range(5000)), sink_, stop=stop.is_set)
                    th = threading.Thread(target=study, daemon=True)
                    th.start()
                    time.sleep(2.0)                # the workers busy before the paced run starts
                res, tel, wall, n = be.paced_run(VirtualRig(), seg, port, rt)
                stop.set()
                if th is not None:
                    th.join(60)
                acc[cond].append(tel.late_ns[:n].copy())
        applied = res.telemetry.get("rt"), res.telemetry.get("pacing")
        for cond, parts in acc.items():
            t = be._tail(np.concatenate(parts))
            extra = f"; study cases done meanwhile {done[cond]}" if cond != "alone" else ""
            print(f"   {cond:<7} {be._tail_text(t)}{extra}")
        print(f"   engine loop rt {applied[0]}, pacing {applied[1]}; {_load()}")
    finally:
        for cl in clusters.values():
            cl.close()
        sink.kill()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=200, help="cases of the Dask runs")
    ap.add_argument("--per-case", type=int, default=40, help="cases of the side-by-side per-case timing")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--duration", type=float, default=None, help="record seconds (default: all of El Centro)")
    ap.add_argument("--paced", type=float, default=None, metavar="S",
                    help="only section 4: S s of paced run per condition")
    ap.add_argument("--no-dask", action="store_true", help="sections 1 and 2 only")
    ap.add_argument("--paced-workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--paced-priorities", default="nice,normal",
                    help="comma list of idle, nice, normal (idle starves on a busy box: its warm-up alone "
                         "may take minutes)")
    args = ap.parse_args(argv)
    print(_load())
    if args.paced:
        paced_beside(args.paced, args.paced_workers, tuple(args.paced_priorities.split(",")))
        return 0
    ns = kernel_ns_per_step(args.repeat)
    print("1. compiled whole-run kernel, El Centro 40 s at 0.5 ms, CPU time, best of", args.repeat)
    for c, v in ns.items():
        verdict = "ok" if v <= 180 else "ABOVE"
        print(f"   {c:<13} {v:6.0f} ns/step  {v * 80000 / 1e6:5.1f} ms/run  {verdict} 180")
    base = {"record": "elcentro", "scale": 0.4, "controller": "clipped-qft"}
    if args.duration:
        base["duration"] = args.duration
    print("2. per case in one process, CPU time (bare = Stepper + run into a buffer; case = CaseRunner.run)")
    for label, param in (("damper axis", "damper.alpha_a"), ("building axis", "structure.k1")):
        for c in ("passive-on", "clipped-qft", "model-qft"):
            spec = {"base": {**base, "controller": c},
                    "random": {"samples": args.per_case + 1, "seed": 1,
                               "params": [{"param": param, "dist": "uniform", "pct": 10}]}}
            b, f, d, r = per_case(spec, args.per_case)
            print(f"   {label:<13} {c:<12} bare {b * 1e3:6.2f} ms  case {f * 1e3:6.2f} ms  "
                  f"ratio {f / b:5.2f}  ({'within' if f / b <= 1.15 else 'over'} 1.15; tracking delay "
                  f"{d * 1e3:.1f} ms of it; the reduced kernel alone {r * 1e3:.1f} ms)")
    if args.no_dask:
        print(_load())
        return 0
    spec = {"base": base,
            "grid": [{"param": "controller", "values": ["passive-on", "clipped-qft", "model-qft"]}],
            "random": {"samples": max(1, args.cases // 3), "seed": 2,
                       "params": [{"param": "damper.alpha_a", "dist": "uniform", "pct": 20},
                                  {"param": "structure.k1", "dist": "uniform", "pct": 10}]}}
    p1, p2 = plain_processes(1), plain_processes(2)
    print(f"3. baseline, plain processes looping the kernel: 1 process {p1:.1f} runs/s, 2 processes "
          f"{p2:.1f} runs/s = {p2 / p1:.2f}x (what this box allows now; {_load()})")
    print(f"   Dask LocalCluster, {_load()}")
    r1 = on_dask(spec, 1)
    r2 = on_dask(spec, 2)
    for w, r in ((1, r1), (2, r2)):
        print(f"   {w} worker(s): {r['n']} cases in {r['wall_s']:.1f} s = {r['cases_per_s']:.1f} "
              f"cases/s; worker CPU {r['worker_cpu_per_case'] * 1e3:.1f} ms/case (tasks, Dask, caching "
              f"included); worker peak RSS {', '.join(f'{x / 2**20:.0f} MiB' for x in r['worker_rss'])}")
    print(f"   2 vs 1 workers: {r2['cases_per_s'] / r1['cases_per_s']:.2f}x (target >= 1.8x; plain processes "
          f"{p2 / p1:.2f}x in the same run)")
    print(f"   runner process peak RSS {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MiB")
    print(f"   extrapolated: 10 000 such cases at {r2['cases_per_s']:.1f} cases/s = "
          f"{10000 / r2['cases_per_s'] / 60:.1f} min on 2 workers (not measured)")
    print(_load())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
