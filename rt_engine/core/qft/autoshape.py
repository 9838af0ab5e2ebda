"""Automatic loop shaping: a controller meeting every bound and robust stability at least HF gain.

The controller is parametrised in root form: log10 gain, log10 corner frequency of each real
(stable, minimum-phase) pole and zero, log10 natural frequency and damping of each complex pair.
``scipy.optimize.differential_evolution`` minimises

    1000 · (spec violations + instability) + log10(HF gain)

where the spec violations are evaluated directly (bounds-free) at the design frequencies for
every template point, plus on a coarse dense-grid subset (so the validation also passes), and
instability is the largest closed-loop pole real part over the template (pole check). A
Nelder–Mead polish follows, then the independent re-check (:func:`recheck_controller`).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import differential_evolution, minimize

from rt_engine.core.qft.autoshape_cost import PopulationCost, decode
from rt_engine.core.qft.controller import Zpk
from rt_engine.core.qft.plant import DesignError

__all__ = ["autoshape", "recheck_controller", "structure_of", "infeasible_frequencies"]

_KEYS = {"n_real_poles", "n_real_zeros", "n_complex_poles", "n_complex_zeros", "seed", "maxiter",
         "popsize", "time_limit_s", "gain_decades"}


def structure_of(G: Zpk | None) -> dict:
    """Counts of real and complex (pairs) poles and zeros of a controller."""
    if G is None:
        return {"n_real_poles": 2, "n_real_zeros": 1, "n_complex_poles": 0, "n_complex_zeros": 0}

    def cnt(r):
        cx = int(np.sum(np.abs(r.imag) > 1e-12 * np.maximum(1, np.abs(r))))
        return r.size - cx, cx // 2
    rp, cp = cnt(G.poles)
    rz, cz = cnt(G.zeros)
    return {"n_real_poles": rp, "n_real_zeros": rz, "n_complex_poles": cp, "n_complex_zeros": cz}


def _int_opt(opts, key, default, lo, hi):
    v = opts.get(key, default)
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise DesignError(f"auto.{key}: must be an integer in [{lo}, {hi}]")
    return v


def _bode_gain(G: Zpk) -> float:
    z = np.prod(-G.zeros).real if G.zeros.size else 1.0
    p = np.prod(-G.poles).real if G.poles.size else 1.0
    return G.gain * z / p


def recheck_controller(ev, G: Zpk) -> dict:
    """Independent re-check without bounds: closed-loop specs over the template and stability.

    Returns
    -------
    dict
        ``{"ok", "design_frequencies_ok", "dense_grid_ok", "robustly_stable", "nyquist_agrees",
        "rows"}``.
    """
    rows = ev.recheck(G)
    val = ev.validation(G)
    st = ev.stability(G)
    robust = st.get("robust")
    failures = []                                   # (deficit dB, text), worst first
    for r in rows:
        if not r["ok"]:
            d = 20 * np.log10(r["worst"] / r["limit"]) if np.isfinite(r["worst"]) else np.inf
            failures.append((d, f"{r['spec']} at {r['f_hz']:g} Hz exceeded by {d:.2f} dB"))
    for v in val:
        if not v["ok"]:
            at = f" at {v['worst_at_hz']:.3g} Hz" if v.get("worst_at_hz") else ""
            failures.append((-v["margin_db"],
                             f"{v['spec']} exceeded on the dense grid{at} by {-v['margin_db']:.2f} dB"))
    if robust is False:
        failures.append((np.inf, "closed loop not robustly stable"))
    failures.sort(key=lambda t: -t[0])
    return {
        "design_frequencies_ok": all(r["ok"] for r in rows),
        "dense_grid_ok": all(v["ok"] for v in val),
        "robustly_stable": robust,
        "nyquist_agrees": st.get("checks_agree"),
        "zero_exclusion": st.get("zero_exclusion"),
        "ok": bool(all(r["ok"] for r in rows) and all(v["ok"] for v in val) and robust is not False),
        "failures": [t for _, t in failures],
        "rows": rows,
    }


def infeasible_frequencies(ev) -> list[str]:
    """Design frequencies where the combined bound leaves no |L0| at any phase (no controller can
    meet the specs there), each with the spec, or the pairs of specs, that cannot be met."""
    import itertools

    from rt_engine.core.qft.bounds import compute_bounds

    out = []
    for f, b in enumerate(ev.bounds):
        if np.any(~np.isnan(b["combined"][0])):
            continue
        alone = [s.name for s, sb in zip(ev.specs, b["specs"], strict=True) if np.all(np.isnan(sb[0]))]
        pairs = []
        if not alone:
            for i, j in itertools.combinations(range(len(ev.specs)), 2):
                sp = [ev.specs[i], ev.specs[j]]
                bb = compute_bounds(sp, ev.omegas[f:f + 1], ev.P[f:f + 1], ev.P0[f:f + 1], ev.phase_deg,
                                    subsets=[ev.subsets[f]])[0]
                if np.all(np.isnan(bb["combined"][0])):
                    pairs.append(f"{sp[0].name} with {sp[1].name}")
        who = " and ".join(alone) + " alone" if alone else (
            "; ".join(pairs) if pairs else "all the specs together")
        out.append(f"no |L0| at any phase meets {who} at {ev.omegas[f] / (2 * np.pi):g} Hz")
    return out


def autoshape(ev, options: dict | None = None, seed_controller: Zpk | None = None,
              clock=None) -> dict:
    """Find a controller satisfying every spec and robust stability with minimal HF gain.

    Parameters
    ----------
    ev : Evaluator
        The design's precomputed evaluator.
    options : dict, optional
        ``n_real_poles``, ``n_real_zeros``, ``n_complex_poles``, ``n_complex_zeros`` (default: the
        seed controller's structure), ``seed`` (0), ``maxiter`` (60), ``popsize`` (10),
        ``time_limit_s`` (4), ``gain_decades`` (6: search down to 10⁻⁶ × the seed gain).
    seed_controller : Zpk, optional
        Seeds the search (its structure and a population member).

    Returns
    -------
    dict
        ``controller`` (JSON), ``controller_zpk``, ``hf_gain``, ``seed_hf_gain``, ``recheck``,
        ``elapsed_s``, ``evaluations``, ``message``.
    """
    opts = dict(options or {})
    unknown = set(opts) - _KEYS
    if unknown:
        raise DesignError(f"auto.{sorted(unknown)[0]}: unknown option")
    st0 = structure_of(seed_controller)
    st = {k: _int_opt(opts, k, st0[k], 0, 6) for k in st0}
    if st["n_real_zeros"] + 2 * st["n_complex_zeros"] > st["n_real_poles"] + 2 * st["n_complex_poles"]:
        raise DesignError("auto: improper structure (more zeros than poles)")
    seed = _int_opt(opts, "seed", 0, 0, 2**31 - 1)
    maxiter = _int_opt(opts, "maxiter", 60, 1, 10000)
    popsize = _int_opt(opts, "popsize", 10, 4, 200)
    tlim = opts.get("time_limit_s", 4.0)
    if isinstance(tlim, bool) or not isinstance(tlim, int | float) or not 0 < tlim <= 600:
        raise DesignError("auto.time_limit_s: must be in (0, 600]")
    decades = opts.get("gain_decades", 6)
    if isinstance(decades, bool) or not isinstance(decades, int | float) or not 0 < decades <= 20:
        raise DesignError("auto.gain_decades: must be in (0, 20]")
    if not ev.polys:
        raise DesignError("auto: needs a polynomial plant (not FRD) for the stability check")

    # The pure library reads no clock: the caller injects one (e.g. the monotonic clock) to enforce
    # time_limit_s; without it only maxiter bounds the search and elapsed_s is None.
    now = clock if clock is not None else (lambda: 0.0)
    t0 = now()
    zero = Zpk(0.0)
    check0 = recheck_controller(ev, zero)
    if check0["ok"] and check0["robustly_stable"]:
        return {
            "controller": zero.to_json(), "controller_zpk": zero, "structure": st, "hf_gain": 0.0,
            "hf_gain_db": None, "seed_hf_gain": seed_controller.hf_gain(10 * float(ev.omegas.max()))
            if seed_controller is not None else None, "gain_at_search_floor": True, "trivial": True,
            "recheck": check0, "elapsed_s": now() - t0 if clock else None, "evaluations": 1,
            "message": "the specs are met without feedback (every template plant is stable and G = 0 "
                       "meets every spec): the least-HF-gain controller is G = 0",
        }
    infeasible = infeasible_frequencies(ev)
    if infeasible:
        return {
            "controller": None, "controller_zpk": seed_controller, "structure": st, "hf_gain": None,
            "hf_gain_db": None, "seed_hf_gain": None, "gain_at_search_floor": False, "trivial": False,
            "infeasible": infeasible, "recheck": check0, "elapsed_s": now() - t0 if clock else None,
            "evaluations": 0, "message": "the specs are infeasible: " + "; ".join(infeasible),
        }
    wmin, wmax = float(ev.omegas.min()), float(ev.omegas.max())
    lw = (np.log10(wmin) - 2, np.log10(wmax) + 2)
    if seed_controller is not None and _bode_gain(seed_controller) != 0:
        g0 = _bode_gain(seed_controller)
    else:
        g0 = 1.0 / float(np.median(np.abs(ev.P0)))
    sign = 1.0 if g0 > 0 else -1.0
    lg = np.log10(abs(g0))
    bounds = [(lg - decades, lg + 3)]
    bounds += [lw] * (st["n_real_poles"] + st["n_real_zeros"])
    bounds += [lw, (0.05, 1.0)] * (st["n_complex_poles"] + st["n_complex_zeros"])
    omega_hf = 10 * wmax
    # the global search on a coarse cost (the precomputed bounds at the design frequencies, every
    # 2nd dense frequency and analysis plant), the polish on the full one (every template point);
    # both vectorised over the population
    coarse = PopulationCost(ev, st, sign, dense_step=2, use_bounds=True, margin_db=0.5)
    full = PopulationCost(ev, st, sign, dense_step=1, margin_db=0.1)

    init = "latinhypercube"
    if seed_controller is not None and structure_of(seed_controller) == st:
        rng = np.random.default_rng(seed)
        n_pop = popsize * len(bounds)
        pop = np.array([rng.uniform(lo, hi, n_pop) for lo, hi in bounds]).T
        pop[0] = _encode(seed_controller, st, bounds)
        init = pop
    deadline = t0 + float(tlim)
    de_deadline = t0 + 0.7 * float(tlim)           # the rest of the budget is the polish's

    def stop(*_args, **_kw):
        return clock is not None and now() > de_deadline

    res = differential_evolution(coarse, bounds, seed=seed, maxiter=maxiter, popsize=popsize, init=init,
                                 tol=1e-6, polish=False, callback=stop, updating="deferred", vectorized=True)
    x = res.x
    t_eval = now()
    f_x = full(x)
    t_eval = now() - t_eval
    maxfev = 400 if clock is None else int(min(400, max(0.0, deadline - now()) / max(t_eval, 1e-4)))
    if maxfev >= 20:
        loc = minimize(full, x, method="Nelder-Mead",
                       options={"maxfev": maxfev, "xatol": 1e-4, "fatol": 1e-6})
        if loc.fun <= f_x and all(lo <= v <= hi for v, (lo, hi) in zip(loc.x, bounds, strict=True)):
            x = loc.x
    G = decode(x, st, sign)
    check = recheck_controller(ev, G)
    elapsed = now() - t0 if clock else None
    hf = G.hf_gain(omega_hf)
    seed_hf = seed_controller.hf_gain(omega_hf) if seed_controller is not None else None
    at_floor = x[0] <= bounds[0][0] + 1e-3
    msg = "re-check passed" if check["ok"] else \
        "no controller found that passes the re-check: " + "; ".join(check["failures"][:3])
    if check["ok"] and at_floor:
        msg += " (gain at the search floor: the specs need no feedback)"
    return {
        "controller": G.to_json(), "controller_zpk": G, "structure": st, "hf_gain": hf,
        "hf_gain_db": float(20 * np.log10(hf)) if hf > 0 else None, "seed_hf_gain": seed_hf,
        "gain_at_search_floor": bool(at_floor), "trivial": False, "recheck": check, "elapsed_s": elapsed,
        "evaluations": coarse.n_evals + full.n_evals, "message": msg,
    }


def _encode(G: Zpk, st: dict, bounds) -> np.ndarray:
    """Inverse of :func:`_decode` for a controller of the same structure (clipped to the bounds)."""
    def real(r):
        return sorted(-x.real for x in r if abs(x.imag) <= 1e-12 * max(1, abs(x)))

    def cplx(r):
        return [(abs(x), -x.real / abs(x)) for x in r if x.imag > 1e-12 * max(1, abs(x))]
    x = [np.log10(abs(_bode_gain(G)))]
    x += [np.log10(max(v, 1e-12)) for v in real(G.poles)]
    x += [np.log10(max(v, 1e-12)) for v in real(G.zeros)]
    for wn, zeta in cplx(G.poles) + cplx(G.zeros):
        x += [np.log10(wn), zeta]
    return np.clip(np.array(x), [b[0] for b in bounds], [b[1] for b in bounds])
