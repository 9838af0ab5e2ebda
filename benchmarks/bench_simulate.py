"""Speed of the batch simulator (numba RK4 kernel) against scipy's solve_ivp on the same equations.

Prints, in one run: the load average; numba compile / cache-load time of a fresh process (and,
with ``--cold``, of a fresh process with an empty numba cache); the time of a full 40 s El Centro
simulation at 0.5 ms for each controller (best of ``--repeat`` after a warm-up) as wall time and
as CPU time of the thread (the honest "one core" figure on a loaded shared box), the real-time
factor and the check against the 40 ms (1000x) target; then the same coupled equations
integrated by ``scipy.integrate.solve_ivp`` (RK45, rtol 1e-9, voltage held per step, the
controller sampled as in the kernel), the time ratio and the agreement of the indices.

    .venv/bin/python benchmarks/bench_simulate.py [--ivp-seconds 10] [--repeat 5] [--cold]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

TARGET_S = 0.040        # issue 2: 40 s of record in <= 40 ms (>= 1000x real time)
SNIPPET = ("import time; t0 = time.monotonic(); import numpy as np; "
           "from rt_engine.core.hybrid import Stepper; from rt_engine.core.params import SimulationParams; "
           "t1 = time.monotonic(); "
           "st = Stepper(SimulationParams(), np.zeros(10)); st.run(np.zeros((5, 21))); "
           "st.step(np.zeros(21)); "
           "print(t1 - t0, time.monotonic() - t1)")


def _fresh_process_load(cache_dir: str | None = None) -> tuple[float, float]:
    """(import s, first Stepper run + step s) in a new interpreter; ``cache_dir``: numba cache to use."""
    env = dict(os.environ)
    if cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = cache_dir
    out = subprocess.run([sys.executable, "-c", SNIPPET], capture_output=True, text=True, check=True, env=env)
    imp, first = (float(v) for v in out.stdout.split())
    return imp, first


def _load() -> str:
    return "load average " + " ".join(f"{v:.2f}" for v in os.getloadavg())


def _ivp_run(params, ag, steps):
    """The coupled derivative of the kernel integrated step by step by solve_ivp (RK45)."""
    from scipy.integrate import solve_ivp

    from rt_engine.core import hybrid as H
    from rt_engine.core.channels import N_CHANNELS

    st = H.Stepper(params, ag[:steps + 1])
    m = st._m
    dt = params.dt
    out = np.empty((steps + 1, N_CHANNELS))
    out[0] = st.initial_row
    dx = np.zeros(H.N_X)
    att = int(m.IP[H.IP_ATT])
    for k in range(steps):
        V, fe, a0, a1 = st.S[H.S_V], st.S[H.S_FE], ag[k], ag[k + 1]
        t0 = k * dt

        def f(t, x, V=V, fe=fe, a0=a0, a1=a1, t0=t0):
            agt = a0 + (a1 - a0) * (t - t0) / dt
            H._coupled(x, 0, agt, V, x[0] / params.s_l, fe, m.Q, att, m.bw, dx, 0)
            return dx.copy()

        sol = solve_ivp(f, (t0, t0 + dt), st.S[:H.N_X].copy(), method="RK45", rtol=1e-9, atol=1e-13)
        st.S[:H.N_X] = sol.y[:, -1]
        st.K[0] = k + 1
        H._sample(st.S, k + 1, st.ag, m.Q, m.IP, m.bw, out[k + 1], st._work)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ivp-seconds", type=float, default=10.0, help="record seconds for the solve_ivp runs")
    ap.add_argument("--repeat", type=int, default=5, help="timed runs per controller (after a warm-up)")
    ap.add_argument("--cold", action="store_true", help="also time a cold compile (empty numba cache)")
    args = ap.parse_args(argv)

    print(_load())
    if args.cold:
        with tempfile.TemporaryDirectory() as d:
            imp, first = _fresh_process_load(d)
        print(f"fresh process, empty numba cache: import {imp * 1e3:.0f} ms, cold compile of the coupled "
              f"kernel (run + step) {first:.1f} s")
    imp, first = _fresh_process_load()
    print(f"fresh process: import {imp * 1e3:.0f} ms, first kernel call (compile or cache load) "
          f"{first * 1e3:.0f} ms")

    from rt_engine.core.channels import N_CHANNELS
    from rt_engine.core.hybrid import Stepper
    from rt_engine.core.indices import compute_indices
    from rt_engine.core.model.ground_motion import load_record
    from rt_engine.core.params import SimulationParams

    rec = load_record("elcentro", 0.4)
    dt = 5e-4
    ag = rec.resample(dt)
    n = ag.size - 1
    print(f"El Centro x 0.4: {n} steps of {dt * 1e3:g} ms = {n * dt:.2f} s of record")
    print(f"{'controller':<14}{'wall best ms':>13}{'median':>8}{'x real time':>13}{'cpu best ms':>13}"
          f"{'median':>8}{'x real time':>13}{'ns/step':>9}")
    runs = {}
    worst = cworst = 0.0
    for c in ("uncontrolled", "passive-off", "passive-on", "clipped-qft", "model-qft"):
        p = SimulationParams(controller=c, dt=dt)
        wall, cpu = [], []
        for _ in range(args.repeat + 1):              # the first one is the warm-up
            st = Stepper(p, ag)
            out = np.empty((n + 1, N_CHANNELS))
            out[0] = st.initial_row
            c0, t0 = time.thread_time(), time.perf_counter()
            st.run(out[1:])
            wall.append(time.perf_counter() - t0)
            cpu.append(time.thread_time() - c0)
        best, med = min(wall[1:]), float(np.median(wall[1:]))
        cbest, cmed = min(cpu[1:]), float(np.median(cpu[1:]))
        worst, cworst = max(worst, best), max(cworst, cbest)
        runs[c] = out
        print(f"{c:<14}{best * 1e3:>13.1f}{med * 1e3:>8.1f}{n * dt / best:>13.0f}{cbest * 1e3:>13.1f}"
              f"{cmed * 1e3:>8.1f}{n * dt / cbest:>13.0f}{cbest / n * 1e9:>9.0f}")
    verdict = {True: "met", False: "NOT met"}
    print(f"target <= {TARGET_S * 1e3:.0f} ms (>= 1000x real time) for the slowest controller: "
          f"CPU time (one core) {cworst * 1e3:.1f} ms {verdict[cworst <= TARGET_S]}, wall time "
          f"{worst * 1e3:.1f} ms {verdict[worst <= TARGET_S]}; {_load()} on {os.cpu_count()} CPUs")
    if worst > TARGET_S >= cworst:
        print("  (wall > CPU time: the process waited for a CPU; see the load average vs the CPU count)")

    m = int(round(args.ivp_seconds / dt))
    print(f"\nsolve_ivp (RK45, rtol 1e-9, per step, voltage held) vs numba RK4, first {m * dt:g} s:")
    ref = runs["uncontrolled"][:m + 1]
    for c in ("passive-on", "clipped-qft", "model-qft"):
        p = SimulationParams(controller=c, dt=dt)
        st = Stepper(p, ag[:m + 1])
        out = np.empty((m + 1, N_CHANNELS))
        out[0] = st.initial_row
        t0 = time.monotonic()
        st.run(out[1:])
        t_nb = time.monotonic() - t0
        t0 = time.monotonic()
        o_ivp = _ivp_run(p, ag, m)
        t_ivp = time.monotonic() - t0
        i_nb, i_ivp = compute_indices(out, ref, p), compute_indices(o_ivp, ref, p)
        diffs = {k: 100 * (i_nb[k] / i_ivp[k] - 1) for k in ("J1", "J2", "J3", "J4", "J5", "J6")}
        print(f"  {c:<12} numba {t_nb * 1e3:7.1f} ms, solve_ivp {t_ivp:6.1f} s, ratio {t_ivp / t_nb:7.0f}x; "
              "index differences % " + " ".join(f"{k}={v:+.3f}" for k, v in diffs.items()))
    print(_load())
    return 0


if __name__ == "__main__":
    sys.exit(main())
