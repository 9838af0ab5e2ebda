"""QFT toolbox speed and accuracy: exact templates against the old 5-point sampling and a dense
101 × 101 template (bounds time, template size, worst disagreement in dB), bounds (3 freqs × 720
phases × 1000-point template) vs a per-point Python loop, re-evaluation after one loop-shaping
edit, automatic loop shaping of each preset.

Run: .venv/bin/python benchmarks/bench_qft.py [--part templates|vibration|rest]
(targets: exact bounds within 0.05 dB of the dense template, bounds ≤ 10 ms, re-eval ≤ 16 ms, auto ≤ 5 s)
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np

from rt_engine.core.qft.bounds import compute_bounds
from rt_engine.core.qft.design import evaluate_design, evaluator_for, parse_description
from rt_engine.core.qft.specs import parse_spec


def best_of(fn, n=5):
    """Median wall time of n runs (the box is shared: medians, not minima)."""
    ts = []
    for _ in range(n):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return float(np.median(ts))


def loop_bounds(specs, omegas, P, P0, psi_deg):
    """Straightforward baseline: per frequency, per phase, per point, closed-form roots in Python."""
    out = []
    for f, omega in enumerate(omegas):
        p0 = abs(P0[f])
        th0 = math.atan2(P0[f].imag, P0[f].real)
        rows = []
        for psi in psi_deg:
            forb = []
            for s in specs:
                w = float(s.weight(np.array([omega]))[0])
                w2 = w * w
                for Pi in P[f]:
                    r = abs(Pi) / p0
                    c = math.cos(math.radians(psi) + math.atan2(Pi.imag, Pi.real) - th0)
                    if s.type == "stability":
                        A, B, C = r * r * (w2 - 1), 2 * w2 * r * c, w2
                    else:
                        A, B, C = w2 * r * r, 2 * w2 * r * c, w2 - (p0 * r) ** 2
                    d = B * B - 4 * A * C
                    if A > 0 and d > 0:
                        sq = math.sqrt(d)
                        lo, hi = (-B - sq) / (2 * A), (-B + sq) / (2 * A)
                        if hi > 0:
                            forb.append((max(lo, 0.0), hi))
            forb.sort()
            gaps, cur = [], 0.0
            for lo, hi in forb:
                if lo > cur:
                    gaps.append((cur, lo))
                cur = max(cur, hi)
            gaps.append((cur, math.inf))
            rows.append(gaps)
        out.append(rows)
    return out


def _dense(name, n, n_third=21):
    """n × n linear grid (a third interval, vibration-model's gain factor z0: n_third points)."""
    from rt_engine.core.qft.presets import preset

    seen = []

    def dense_param(v):
        if isinstance(v, dict) and "interval" in v:
            seen.append(v)
            return {"interval": v["interval"], "n": n if len(seen) <= 2 else n_third, "spacing": "linear"}
        return v
    params = {k: dense_param(v) for k, v in preset(name)["params"].items()}
    return {"preset": name, "params": params, "template": "grid"}


def _dense_outline(dd, P0, ref, discrepancy_db):
    """The same 101 × 101 template from its outline: the grid's points on the parameter box's
    edges (101 per edge, no refinement, no tangency points) with the critical region removed
    (``compute_bounds(template=...)``), against the brute force over all its points."""
    from rt_engine.core.qft.template import TemplateOptions, exact_template

    T = exact_template(dd.plant, dd.omegas, TemplateOptions(initial=101, tol=10.0, max_spacing=90.0))
    nf = len(dd.omegas)
    sub = [np.arange(T.P.shape[1])] * nf

    def bounds():
        return compute_bounds(dd.specs, dd.omegas, T.P, P0, dd.phase_deg, template=T, subsets=sub)
    t = time.perf_counter()
    b = bounds()                                             # first call: finds the interior points
    t_first = time.perf_counter() - t
    t_b = best_of(bounds, n=9)
    worst = np.max([discrepancy_db(b[f]["combined"], ref[f]["combined"]) for f in range(nf)], axis=0)
    used = [T.bound_points(f, sub[f]).size for f in range(nf)]
    return (f"  dense 101 x 101 from its outline: {T.P.shape[1]} edge points ({used} used per frequency), "
            f"bounds {t_b * 1e3:.1f} ms (first call {t_first * 1e3:.0f} ms), combined bound vs the brute "
            f"force over every point: unsafe {worst[0]:.3f} dB, conservative {worst[1]:.3f} dB")


def templates(names=("paper-clipped", "paper-model", "vibration-clipped", "vibration-model")):
    """Exact vs old 5-point grid vs dense 101 × 101: points, bounds time, worst dB disagreement."""
    sys.path.insert(0, "tests/qft")
    from qft_brute import discrepancy_db

    from rt_engine.core.qft.design import _CACHE

    for name in names:
        dd = parse_description(_dense(name, 101))
        Pd, P0 = dd.plant.response(dd.omegas), dd.plant.nominal_response(dd.omegas)
        ref = compute_bounds(dd.specs, dd.omegas, Pd, P0, dd.phase_deg)
        t = time.perf_counter()
        compute_bounds(dd.specs, dd.omegas, Pd, P0, dd.phase_deg)
        t_dense = time.perf_counter() - t                    # one run (the reference takes seconds)
        rows = [_dense_outline(dd, P0, ref, discrepancy_db)]
        for label, desc in (("old grid 5 pts/interval", {"preset": name, "template": "grid"}),
                            ("exact (default)", {"preset": name})):
            _CACHE.clear()
            t = time.perf_counter()
            ev = evaluator_for(parse_description(desc))
            t_build = time.perf_counter() - t
            kw = {"template": ev.template, "subsets": ev.subsets}
            def bounds(ev=ev, kw=kw):
                compute_bounds(ev.specs, ev.omegas, ev.P, ev.P0, ev.phase_deg, **kw)
            t_b = best_of(bounds, n=9)
            nf = len(ev.omegas)
            unsafe = max(discrepancy_db(ev.bounds[f]["combined"], ref[f]["combined"])[0] for f in range(nf))
            cons = max(discrepancy_db(ev.bounds[f]["combined"], ref[f]["combined"])[1] for f in range(nf))
            pts = ev.template.report["n_points_per_frequency"] if ev.template else [ev.P.shape[1]] * nf
            rows.append(f"  {label}: points per frequency {pts}, bounds {t_b * 1e3:.1f} ms (evaluator incl. "
                        f"template {t_build * 1e3:.0f} ms), combined bound vs dense: unsafe {unsafe:.3f} dB, "
                        f"conservative {cons:.3f} dB")
        print(f"{name}: dense template {Pd.shape[1]} points x {len(dd.omegas)} frequencies x "
              f"{dd.phase_deg.size} phases, bounds {t_dense * 1e3:.0f} ms (the reference; "
              f"{t_dense * 1e3 / len(dd.omegas):.1f} ms per frequency)")
        print("\n".join(rows) + "   (targets: <= 0.05 dB, <= 10 ms)")


def vibration():
    """Automatic loop shaping on the vibration presets, independently re-checked; an infeasible spec."""
    sys.path.insert(0, "tests/qft")
    from test_vibration_presets import independent_check

    from rt_engine.core.qft.presets import preset

    for name in ("vibration-clipped", "vibration-model"):
        evaluate_design({"preset": name})          # evaluator built and cached (as the web app has it)
        t = time.monotonic()
        r = evaluate_design({"preset": name, "auto": True}, clock=time.monotonic)
        t_auto = time.monotonic() - t
        c = r["controller"]
        worst, max_pole = independent_check(preset(name), c)
        chk = (f"python-control over a 13^k box x 1500 freqs: worst margins "
               f"{ {k: round(v, 2) for k, v in worst.items()} } dB, "
               f"max closed-loop pole real part {max_pole:.3g}")
        print(f"{name}: autoshape {t_auto:.2f} s (target <= 5 s): {r['auto']['message']}; verdict ok "
              f"{r['verdict']['ok']}, robustly stable {r['stability']['robust']}; G: gain {c['gain']:.4g}, "
              f"zeros {c['zeros']}, poles {c['poles']}; "
              f"independent check {chk}")

    d = preset("vibration-clipped")
    d["specs"][2]["weight"] = 0.4                  # as tests/qft/test_vibration_presets.py
    r = evaluate_design({**d, "auto": True}, clock=time.monotonic)
    print(f"infeasible spec (damper capacity 0.4 instead of 1.245): {r['auto']['message'][:300]}")


def main():
    """``--part templates|vibration|rest`` runs one part (default: all)."""
    import os
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores (figures are medians)")
    part = sys.argv[sys.argv.index("--part") + 1] if "--part" in sys.argv else "all"
    if part in ("all", "templates"):
        templates()
    if part in ("all", "vibration"):
        vibration()
    if part not in ("all", "rest"):
        return
    d = parse_description({"preset": "paper-clipped", "params": {
        "m1": 115.66, "c11": {"interval": [41.36 * 0.95, 41.36 * 1.05], "n": 40},
        "k11": {"interval": [56720 * 0.95, 56720 * 1.05], "n": 25}}, "template": "grid"})
    P, P0 = d.plant.response(d.omegas), d.plant.nominal_response(d.omegas)
    psi = -np.arange(720) * 0.5
    print(f"template: {P.shape[1]} points × {P.shape[0]} frequencies × {psi.size} phases")
    t = time.perf_counter()
    compute_bounds(d.specs, d.omegas, P, P0, psi, method="numba")       # first call: load/compile kernels
    compute_bounds(d.specs, d.omegas, P, P0, psi, method="numba-sort")
    print(f"first numba call (cache load or compile): {(time.perf_counter() - t) * 1e3:.0f} ms")
    for label, specs in (("W1 only", d.specs[:1]), ("W1 + W3 (preset)", d.specs)):
        t_np = best_of(lambda s=specs: compute_bounds(s, d.omegas, P, P0, psi, method="numpy"))
        t_ns = best_of(lambda s=specs: compute_bounds(s, d.omegas, P, P0, psi, method="numba-sort"))
        t_nb = best_of(lambda s=specs: compute_bounds(s, d.omegas, P, P0, psi, method="numba"), n=15)
        t_loop = best_of(lambda s=specs: loop_bounds(s, d.omegas, P, P0, psi), n=1)
        print(f"bounds {label}: numba (default, windows+merge) {t_nb * 1e3:.1f} ms, numba-sort "
              f"{t_ns * 1e3:.1f} ms, numpy {t_np * 1e3:.1f} ms, python loop {t_loop * 1e3:.0f} ms "
              f"(loop/numba {t_loop / t_nb:.0f}x)  target <= 10 ms")
    spec = parse_spec({"type": "stability", "weight": 2}, 0)
    assert spec.type == "stability"

    for preset in ("paper-clipped", "paper-model"):
        base = {"preset": preset}
        evaluate_design(base)                      # builds and caches the evaluator
        ctrl = evaluate_design(base)["controller"]
        edits = [dict(ctrl, gain=ctrl["gain"] * (1 + 0.01 * k)) for k in range(10)]
        ts = []
        for e in edits:
            t = time.monotonic()
            evaluate_design({**base, "controller": e})
            ts.append(time.monotonic() - t)
        ev = evaluator_for(parse_description(base))

        def cold(ev=ev):
            type(ev)(ev.plant, ev.omegas, ev.specs, ev.phase_deg, ev.dense)
        t_cold = best_of(cold, n=3)
        ts_e = []
        for k in range(10):
            t = time.perf_counter()
            evaluate_design({**base, "edits": [{"op": "add_lead_lag", "w": 10 + k, "phase_deg": 30},
                                               {"op": "add_notch", "wn": 40, "depth_db": 6, "width": 0.5}]})
            ts_e.append(time.perf_counter() - t)
        print(f"{preset}: re-evaluation with 'edits' (add lead/lag + notch) median "
              f"{np.median(ts_e) * 1e3:.1f} ms, max {max(ts_e) * 1e3:.1f} ms (target <= 16 ms)")
        print(f"{preset}: re-evaluation after one edit (evaluate_design, JSON out) median "
              f"{np.median(ts) * 1e3:.1f} ms, max {max(ts) * 1e3:.1f} ms (target <= 16 ms); "
              f"controller-independent precompute {t_cold * 1e3:.1f} ms")
        t = time.monotonic()
        r = evaluate_design({**base, "auto": True})
        t_auto = time.monotonic() - t
        a = r["auto"]
        print(f"{preset}: autoshape {t_auto:.2f} s (target <= 5 s): {a['message']}; "
              f"HF gain {a['hf_gain']:.3g} vs paper {a['seed_hf_gain']:.3g}")
    fb = {"plant": {"num": ["k"], "den": [1, "a", 0]},
          "params": {"k": {"interval": [1, 10], "n": 4}, "a": {"interval": [1, 5], "n": 4}},
          "frequencies_hz": [0.02, 0.1, 0.5, 2],
          "specs": [{"type": "stability", "weight": 1.3},
                    {"type": "sensitivity", "weight": {"table": [[0.01, 0.05], [0.1, 0.5], [1, 1.3]]}}],
          "controller": {"gain": 1, "zeros": [-1], "poles": [-10]}, "auto": {"time_limit_s": 4}}
    sys.path.insert(0, "tests/qft")
    from test_prefilter import TRACK
    evaluate_design(TRACK)
    t = time.perf_counter()
    r = evaluate_design({**TRACK, "auto_prefilter": True})
    print(f"auto prefilter (textbook tracking problem): {time.perf_counter() - t:.2f} s: "
          f"{r['auto_prefilter']['message']}, structure {r['auto_prefilter']['structure']}")
    t = time.monotonic()
    r = evaluate_design(fb)
    print(f"feedback-needing test problem: autoshape {time.monotonic() - t:.2f} s: {r['auto']['message']}, "
          f"HF gain {r['auto']['hf_gain']:.3g}")


if __name__ == "__main__":
    main()
