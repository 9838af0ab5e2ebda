"""The JSON-serialisable design result (format documented in docs/qft.md, "Design result").

Infinite magnitudes are written as ``null`` (JSON has no infinity): an allowed interval
``[null, -4.0]`` means "|L0| ≤ −4 dB", ``[2.1, null]`` means "|L0| ≥ 2.1 dB".
"""

from __future__ import annotations

import numpy as np

from rt_engine.qft.controller import Zpk
from rt_engine.qft.plant import nichols

__all__ = ["build_result", "intervals_db", "RESULT_VERSION"]

RESULT_VERSION = 1


def _f(x, nd=4):
    """Finite float rounded, or None for ±inf/NaN."""
    x = float(x)
    return round(x, nd) if np.isfinite(x) else None


def _fl(arr, nd=4):
    a = np.round(np.asarray(arr, dtype=float).ravel(), nd)
    fin = np.isfinite(a)
    if fin.all():
        return a.tolist()
    return [x if ok else None for x, ok in zip(a.tolist(), fin.tolist(), strict=True)]


def intervals_db(a_lo: np.ndarray, a_hi: np.ndarray, p0_db: float = 0.0) -> list:
    """Per phase: list of allowed ``[lo_db, hi_db]`` of |L0| (null = unbounded); [] = no solution."""
    with np.errstate(divide="ignore", invalid="ignore"):
        lo = np.round(20 * np.log10(a_lo), 4)
        hi = np.round(20 * np.log10(a_hi), 4)
    valid = ~np.isnan(lo)
    lo = np.where(np.isfinite(lo), lo, np.nan).tolist()
    hi = np.where(np.isfinite(hi), hi, np.nan).tolist()
    out = []
    for lrow, hrow, vrow in zip(lo, hi, valid.tolist(), strict=True):
        out.append([[None if a != a else a, None if b != b else b]
                    for a, b, v in zip(lrow, hrow, vrow, strict=True) if v])
    return out


def _controller_json(G: Zpk | None, omega_hf: float):
    if G is None:
        return None
    d = G.to_json()
    hf = G.hf_gain(omega_hf)
    d["hf_gain"] = hf
    d["hf_gain_db"] = _f(20 * np.log10(hf)) if hf > 0 else None
    num, den = G.num_den()
    d["num"], d["den"] = num.tolist(), den.tolist()
    return d


def build_result(design, ev, G: Zpk | None, auto_report: dict | None = None,
                 prefilter_report: dict | None = None) -> dict:
    """Assemble the design result for a parsed design, its evaluator and a controller.

    Parameters
    ----------
    design : Design
    ev : Evaluator
    G : Zpk or None
        The controller (None: templates and bounds only).
    auto_report : dict, optional
        The automatic loop shaper's report.
    prefilter_report : dict, optional
        The automatic prefilter design's report (``result["auto_prefilter"]``).
    """
    omega_hf = 10 * float(ev.omegas.max())
    static = getattr(ev, "_static_json", None)
    if static is None:
        static = ev._static_json = _static_part(ev)
    res = {
        "version": RESULT_VERSION,
        "name": design.name,
        "description": design.normalized,
        **static,
        "omega_hf": omega_hf,
        "controller": _controller_json(G, omega_hf),
        "prefilter": design.prefilter.to_json() if design.prefilter is not None else None,
    }
    if G is not None:
        res.update(analyse(ev, G, design.prefilter))
    if auto_report is not None:
        res["auto"] = {k: v for k, v in auto_report.items() if k != "controller_zpk"}
    if prefilter_report is not None:
        res["auto_prefilter"] = {k: v for k, v in prefilter_report.items() if k != "prefilter_zpk"}
    return res


def _static_part(ev) -> dict:
    """The controller-independent part of the result (computed once per evaluator)."""
    f_hz = ev.omegas / (2 * np.pi)
    templates = []
    for f in range(ev.omegas.size):
        ph, mag = nichols(ev.P[f])
        ph0, mag0 = nichols(np.array([ev.P0[f]]))
        templates.append({"f_hz": float(f_hz[f]), "phase_deg": _fl(ph, 3), "mag_db": _fl(mag, 3),
                          "nominal": [_f(ph0[0], 3), _f(mag0[0], 3)]})
    bounds = []
    for f, b in enumerate(ev.bounds):
        comb = intervals_db(*b["combined"])
        bounds.append({
            "f_hz": float(f_hz[f]),
            "combined": comb,
            "specs": {s.name: intervals_db(*sb) for s, sb in zip(ev.specs, b["specs"], strict=True)},
            "infeasible_phases": [float(ev.phase_deg[i]) for i, row in enumerate(comb) if not row],
        })
    return {
        "frequencies_hz": f_hz.tolist(),
        "specs": [s.to_json() for s in ev.specs],
        "n_template_points": int(ev.P.shape[1]),
        "templates": templates,
        "phase_grid_deg": ev.phase_deg.tolist(),
        "bounds": bounds,
        "open_loop": _open_loop_check(ev),
    }


def _open_loop_check(ev) -> dict:
    """Whether no feedback at all (G = 0) already meets every spec at the design frequencies."""
    rows = ev.recheck(Zpk(0.0))
    return {"meets_specs_at_design_frequencies": all(r["ok"] for r in rows)}


def analyse(ev, G: Zpk, F: Zpk | None = None) -> dict:
    """Loop curve, margins, stability, dense-grid validation, re-check and verdict for one controller."""
    margins = ev.margins(G)
    names = [s.name for s in ev.specs]
    points = []
    for f, m in enumerate(margins):
        points.append({
            "f_hz": float(ev.omegas[f] / (2 * np.pi)), "phase_deg": _f(m["phase_deg"]),
            "mag_db": _f(m["mag_db"]), "margin_db": _f(m["margin_db"], 6),
            "in_bounds": bool(m["margin_db"] >= -1e-9),
            "per_spec": {n: _f(v, 6) for n, v in zip(names, m["per_spec"], strict=True)},
            "per_spec_ok": {n: bool(v >= -1e-9) for n, v in zip(names, m["per_spec"], strict=True)},
        })
    stab = ev.stability(G)
    val = ev.validation(G, F)
    for v in val:
        for key in ("worst_db", "worst_low_db", "bound_db", "bound_low_db"):
            if key in v:
                v[key] = _fl(v[key], 3)
        v["margin_db"] = _f(v["margin_db"], 4)
    rows = ev.recheck(G)
    meets = all(p["in_bounds"] for p in points)
    recheck_ok = all(r["ok"] for r in rows)
    robust = stab.get("robust")
    summary = []
    for p in points:
        for n in names:
            if not p["per_spec_ok"][n]:
                summary.append(f"{n} violated at {p['f_hz']:g} Hz (margin {p['per_spec'][n]} dB)")
    if robust is False:
        n_bad = stab["n_unstable_plants"]
        summary.append(f"closed loop unstable for {n_bad} of {ev.P.shape[1]} template plants")
    if robust is not None and not stab["nominal"]:
        summary.append("nominal closed loop unstable")
    for v in val:
        if not v["ok"]:
            summary.append(f"{v['spec']} exceeded on the dense grid (worst margin {v['margin_db']} dB)")
    return {
        "loop": {k: (_fl(v, 3) if k != "f_hz" else _fl(v, 6)) for k, v in ev.loop_curve(G).items()},
        "design_points": points,
        "stability": stab,
        "validation": val,
        "recheck": rows,
        "verdict": {
            "meets_bounds": meets,
            "recheck_ok": recheck_ok,
            "bounds_and_recheck_agree": meets == recheck_ok,
            "robustly_stable": robust,
            "validation_ok": all(v["ok"] for v in val),
            "ok": bool(meets and recheck_ok and robust is not False and all(v["ok"] for v in val)),
            "summary": summary,
        },
    }
