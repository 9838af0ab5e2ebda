"""The JSON-serialisable design result (format documented in docs/qft.md, "Design result").

Infinite magnitudes are written as ``null`` (JSON has no infinity): an allowed interval
``[null, -4.0]`` means "|L0| ≤ −4 dB", ``[2.1, null]`` means "|L0| ≥ 2.1 dB".
"""

from __future__ import annotations

import numpy as np

from rt_engine.core.qft.controller import Zpk
from rt_engine.core.qft.plant import nichols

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


_STATIC_KEYS = ("templates", "bounds", "phase_grid_deg")


def build_result(design, ev, G: Zpk | None, auto_report: dict | None = None,
                 prefilter_report: dict | None = None, parts: str = "all") -> dict:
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
    parts : {"all", "analysis"}
        ``"analysis"`` leaves out the controller-independent bulk (templates, bounds, phase grid),
        the loop curve and the validation's limit curves, and rounds the validation's worst-case
        curves to 0.01 dB: the payload of one interactive edit.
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
    from rt_engine.core.qft.presets import LAW_OF, NOTES

    notes = list(NOTES.get(design.preset or "", []))
    notes.append(static["open_loop"]["explanation"])
    if G is not None:
        res.update(analyse(ev, G, design.prefilter))
        if res.get("unstable_explanation"):
            notes.append(res["unstable_explanation"])
    res["notes"] = notes
    res["preset"] = design.preset
    res["law"] = LAW_OF.get(design.preset or "")
    res["parts"] = parts
    if parts == "analysis":
        for k in _STATIC_KEYS + ("loop", "description"):
            res.pop(k, None)
        for v in res.get("validation", []):
            for k in ("bound_db", "bound_low_db"):
                v.pop(k, None)
            for k in ("worst_db", "worst_low_db"):
                if k in v:
                    v[k] = _fl(np.array(v[k], dtype=float), 2)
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
        ph0, mag0 = nichols(np.array([ev.P0[f]]))
        entry = {"f_hz": float(f_hz[f]), "nominal": [_f(ph0[0], 3), _f(mag0[0], 3)]}
        if ev.template is not None:
            loops = ev.template.display_outlines(f)
            pts = np.concatenate(loops) if loops else ev.P[f][:0]
            entry["outlines"] = []
            for lp in loops:
                ph, mag = _continuous_nichols(lp)
                entry["outlines"].append({"phase_deg": _fl(ph, 2), "mag_db": _fl(mag, 3)})
            ph, mag = nichols(pts)
        else:
            ph, mag = nichols(ev.P[f])
        entry["phase_deg"], entry["mag_db"] = _fl(ph, 2), _fl(mag, 3)
        templates.append(entry)
    bounds = []
    for f, b in enumerate(ev.bounds):
        comb = intervals_db(*b["combined"])
        bounds.append({
            "f_hz": float(f_hz[f]),
            "combined": comb,
            "specs": {s.name: intervals_db(*sb) for s, sb in zip(ev.specs, b["specs"], strict=True)},
            "infeasible_phases": [float(ev.phase_deg[i]) for i, row in enumerate(comb) if not row],
        })
    if ev.template is not None:
        tmpl = dict(ev.template.report)
    else:
        tmpl = {"method": "grid" if ev.polys else "frd", "n_points": int(ev.P.shape[1]), "converged": None,
                "warnings": []}
    return {
        "frequencies_hz": f_hz.tolist(),
        "specs": [s.to_json() for s in ev.specs],
        "n_template_points": int(ev.P.shape[1]),
        "template": tmpl,
        "templates": templates,
        "phase_grid_deg": ev.phase_deg.tolist(),
        "bounds": bounds,
        "open_loop": _open_loop_check(ev),
    }


def _continuous_nichols(values):
    """Nichols coordinates along a curve with the phase unwrapped (an outline must not jump 360°),
    placed so that its first point lies in (−360°, 0]."""
    ph = np.degrees(np.unwrap(np.angle(values)))
    if ph.size:
        ph -= 360.0 * np.ceil(ph[0] / 360.0)
    with np.errstate(divide="ignore"):
        return ph, 20 * np.log10(np.abs(values))


def _open_loop_check(ev) -> dict:
    """Whether no feedback at all (G = 0) already meets every spec — and, in words, why (not)."""
    zero = Zpk(0.0)
    rows = ev.recheck(zero)
    val = ev.validation(zero)
    at_design = all(r["ok"] for r in rows)
    dense_ok = all(v["ok"] for v in val)
    lines = []
    for s, v in zip(ev.specs, val, strict=True):
        wd = np.asarray(v["worst_db"], dtype=float)
        k = int(np.argmax(wd))
        f_peak = ev.dense[k] / (2 * np.pi)
        peak = "0" if not np.isfinite(wd[k]) else f"{10 ** (wd[k] / 20):.3g} at {f_peak:.3g} Hz"
        what = {"stability": "|L/(1+L)| = 0", "noise": "|L/(1+L)| = 0", "input_effort": "|G P/(1+L)| = 0",
                "control_effort": "|G/(1+L)| = 0", "sensitivity": "|1/(1+L)| = 1",
                "relative_disturbance": "|P/(1+L)|/|P| = 1", "input_disturbance": "|P/(1+L)| = |P|",
                "tracking": "|L/(1+L)| = 0"}[s.type]
        ok = v["ok"] and all(r["ok"] for r in rows if r["spec"] == s.name)
        lines.append(f"{s.name}: with G = 0 {what}, peak over the template {peak}, "
                     f"margin {v['margin_db']:+.1f} dB ({'met' if ok else 'not met'})")
    if at_design and dense_ok:
        why = ("No feedback is needed to meet these specs — G = 0 meets every one: " + "; ".join(lines)
               + ". The specs do not ask for any reduction of the response.")
    else:
        why = "Feedback is needed: " + "; ".join(line for line in lines if line.endswith("(not met)")) + "."
    return {"meets_specs_at_design_frequencies": at_design, "meets_specs": bool(at_design and dense_ok),
            "explanation": why}


def _worst_params(ev, rows) -> dict:
    """id(row) -> "name = value, ..." of the template plant with the row's worst value."""
    if not getattr(ev, "polys", False):
        return {}
    grid = ev.plant.grid()
    out = {}
    for r in rows:
        k = r.get("worst_point")
        if k is None or not grid:
            continue
        vals = {n: float(v[k]) for n, v in grid.items() if np.unique(v).size > 1}
        r["worst_params"] = vals
        out[id(r)] = ", ".join(f"{n} = {v:.5g}" for n, v in vals.items())
    return out


def _instability_explanation(ev, G: Zpk, stab: dict) -> str | None:
    """Why the nominal linear loop is unstable: its −180° crossings above 0 dB and the RHP poles."""
    if stab.get("nominal") is not False:
        return None
    from rt_engine.core.qft.loop import closed_loop_poles

    num, den = G.num_den()
    poles = closed_loop_poles(num, den, ev.plant.num_nominal, ev.plant.den_nominal)[0]
    rhp = sorted({complex(round(p.real, 2), round(abs(p.imag), 2)) for p in poles if p.real >= 0},
                 key=lambda z: -z.real)
    w = ev.nyq                                         # fine across the plant's modes
    L0 = G.response(w) * ev.plant.nominal_response(w)
    f, ph, mag = w / (2 * np.pi), np.degrees(np.unwrap(np.angle(L0))), 20 * np.log10(np.abs(L0))
    k = np.floor((ph + 180.0) / 360.0)
    cross = np.flatnonzero(np.diff(k) != 0)
    above = [(f[i], mag[i]) for i in cross if mag[i] > 0]
    txt = "The nominal linear loop is unstable: closed-loop poles " + ", ".join(
        f"{z.real:g} ± {z.imag:g}j" if z.imag else f"{z.real:g}" for z in rhp)
    if above:
        txt += "; L0 crosses −180° at " + ", ".join(f"{a:.3g} Hz with |L0| = {b:+.1f} dB"
                                                     for a, b in above[:3])
        txt += " (above 0 dB: gain margin below 0 dB)"
    if stab.get("nyquist_conclusive"):
        txt += f"; the Nyquist count gives {max(stab['nyquist_unstable_poles'])} RHP poles"
    return txt + "."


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
    worst_params = _worst_params(ev, rows)
    for p in points:
        for n in names:
            if not p["per_spec_ok"][n]:
                r = next((r for r in rows if r["spec"] == n and abs(r["f_hz"] - p["f_hz"]) < 1e-9), None)
                where = worst_params.get(id(r)) if r is not None else None
                summary.append(f"{n} violated at {p['f_hz']:g} Hz (margin {p['per_spec'][n]} dB)"
                               + (f", worst template plant {where}" if where else ""))
    if robust is False and stab["n_unstable_plants"]:
        n_bad = stab["n_unstable_plants"]
        summary.append(f"closed loop unstable for {n_bad} of {stab['n_plants_checked']} checked "
                       "template plants")
    zx = stab.get("zero_exclusion")
    if zx and not zx["ok"]:
        summary.append(f"a plant inside the template has a closed-loop pole on the jω axis at "
                       f"{zx['omega_hz']:.4g} Hz (zero exclusion fails): not robustly stable over the box")
    if robust is not None and not stab["nominal"]:
        summary.append("nominal closed loop unstable")
    for v in val:
        if not v["ok"]:
            summary.append(f"{v['spec']} exceeded on the dense grid (worst margin {v['margin_db']} dB)")
    unstable_why = _instability_explanation(ev, G, stab)
    return {
        "unstable_explanation": unstable_why,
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
