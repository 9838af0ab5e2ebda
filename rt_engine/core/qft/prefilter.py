"""Automatic prefilter design for tracking specs: W6a ≤ |F·L/(1+L)| ≤ W6b over the template.

With the feedback controller G fixed, the template spread of T = L/(1+L) is fixed; at each
frequency F must place the whole spread inside the tracking band:

    W6a(ω) / min_i |T_i(jω)|  ≤  |F(jω)|  ≤  W6b(ω) / max_i |T_i(jω)|

(feasible where the spread ≤ W6b/W6a, i.e. where G meets the tracking bound). F is sought as
``F(s) = K ∏(1 + s/z_k) / ∏(1 + s/p_k)`` (stable, minimum phase, proper; only |F| matters) on the
design frequencies and the dense grid: differential evolution over log10 K and log10 corners
minimises the squared dB violation of the band (shrunk by min(¼ width, 0.05 dB) per side, to land
strictly inside) plus a small pull towards its centre,
structures tried from the simplest (a gain) up to ``n_poles`` poles. The result is re-checked
independently (:func:`recheck_prefilter`): |F·T_i| against both weights, every template point,
design frequencies and dense grid, evaluated directly from the plant responses.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import differential_evolution

from rt_engine.core.qft.controller import Zpk
from rt_engine.core.qft.plant import DesignError

__all__ = ["tracking_band", "design_prefilter", "recheck_prefilter"]

_KEYS = {"n_poles", "n_zeros", "seed", "maxiter", "time_limit_s"}


def _tracking_specs(ev):
    specs = [s for s in ev.specs if s.type == "tracking"]
    if not specs:
        raise DesignError("auto_prefilter: the design has no tracking spec")
    return specs


def _T(P, G):
    L = P * G[:, None]
    with np.errstate(all="ignore"):
        return np.abs(L / (1 + L))


def tracking_band(ev, G: Zpk):
    """Allowed |F| band (linear) on the design frequencies followed by the dense grid.

    Returns
    -------
    omega, lo, hi : ndarray
        Frequencies (rad/s) and the band; lo > hi where G does not meet the spread bound.
    """
    omega = np.concatenate([ev.omegas, ev.dense])
    T_des = _T(ev.P, G.response(ev.omegas))              # the template's points differ in number
    T_dense = _T(ev.Pd, G.response(ev.dense))            # (an exact template samples its boundary)
    t_min = np.concatenate([T_des.min(axis=1), T_dense.min(axis=1)])
    t_max = np.concatenate([T_des.max(axis=1), T_dense.max(axis=1)])
    lo = np.zeros(omega.size)
    hi = np.full(omega.size, np.inf)
    for s in _tracking_specs(ev):
        lo = np.maximum(lo, s.lower(omega) / t_min)
        hi = np.minimum(hi, s.weight(omega) / t_max)
    return omega, lo, hi


def _log_mag(x, n_p, n_z, omega):
    """log10 |F(jω)| for parameter vector(s) x, shape (D,) or (D, S) → (W,) or (S, W)."""
    x = np.asarray(x, float)
    lw = np.log10(omega)
    xs = x.reshape(x.shape[0], -1)
    out = np.repeat(xs[0][:, None], lw.size, axis=1)
    for k in range(n_p):
        out -= 0.5 * np.log10(1 + 10 ** (2 * (lw[None, :] - xs[1 + k][:, None])))
    for k in range(n_z):
        out += 0.5 * np.log10(1 + 10 ** (2 * (lw[None, :] - xs[1 + n_p + k][:, None])))
    return out[0] if x.ndim == 1 else out


def _zpk(x, n_p, n_z) -> Zpk:
    p = [10 ** x[1 + k] for k in range(n_p)]
    z = [10 ** x[1 + n_p + k] for k in range(n_z)]
    gain = 10 ** x[0] * np.prod(p) / np.prod(z) if z or p else 10 ** x[0]
    return Zpk(float(gain), -np.array(z, float), -np.array(p, float))


def recheck_prefilter(ev, G: Zpk, F: Zpk) -> dict:
    """Independent re-check: W6a ≤ |F·T_i| ≤ W6b for every template point, design frequencies and dense grid.

    Returns
    -------
    dict
        ``{"ok", "design_frequencies_ok", "dense_grid_ok", "margin_db", "worst_at_hz"}`` (margin:
        the smallest dB distance to either weight, negative if violated).
    """
    out = {}
    worst, at = np.inf, None
    for label, omega, P in (("design_frequencies_ok", ev.omegas, ev.P), ("dense_grid_ok", ev.dense, ev.Pd)):
        L = P * G.response(omega)[:, None]
        with np.errstate(all="ignore"):
            FT = np.abs(F.response(omega)[:, None] * L / (1 + L))
        ok = True
        for s in _tracking_specs(ev):
            m = np.minimum(20 * np.log10(s.weight(omega)[:, None] / FT),
                           20 * np.log10(FT / s.lower(omega)[:, None])).min(axis=1)
            k = int(np.argmin(m))
            ok &= bool(m[k] >= -1e-9)
            if m[k] < worst:
                worst, at = float(m[k]), float(omega[k] / (2 * np.pi))
        out[label] = ok
    out["margin_db"] = worst
    out["worst_at_hz"] = at
    out["ok"] = bool(out["design_frequencies_ok"] and out["dense_grid_ok"])
    return out


def _int(opts, key, default, lo, hi):
    v = opts.get(key, default)
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise DesignError(f"auto_prefilter.{key}: must be an integer in [{lo}, {hi}]")
    return v


def design_prefilter(ev, G: Zpk, options: dict | None = None, clock=None) -> dict:
    """Find a prefilter F (gain, up to ``n_poles`` real poles, ``n_zeros`` zeros) inside the tracking band.

    Parameters
    ----------
    ev : Evaluator
    G : Zpk
        The feedback controller (fixed).
    options : dict, optional
        ``n_poles`` (max, default 3), ``n_zeros`` (max, default 2, ≤ poles), ``seed`` (0),
        ``maxiter`` (60 per structure), ``time_limit_s`` (4).

    Returns
    -------
    dict
        ``prefilter`` (JSON), ``prefilter_zpk``, ``structure``, ``band_feasible`` (G meets the spread
        everywhere), ``recheck`` (:func:`recheck_prefilter`), ``elapsed_s``, ``message``.
    """
    opts = dict(options or {})
    unknown = set(opts) - _KEYS
    if unknown:
        raise DesignError(f"auto_prefilter.{sorted(unknown)[0]}: unknown option")
    n_p_max = _int(opts, "n_poles", 3, 0, 6)
    n_z_max = min(_int(opts, "n_zeros", 2, 0, 6), n_p_max)
    seed = _int(opts, "seed", 0, 0, 2**31 - 1)
    maxiter = _int(opts, "maxiter", 60, 1, 10000)
    tlim = opts.get("time_limit_s", 4.0)
    if isinstance(tlim, bool) or not isinstance(tlim, int | float) or not 0 < tlim <= 600:
        raise DesignError("auto_prefilter.time_limit_s: must be in (0, 600]")
    # injected clock (see autoshape): without one only maxiter bounds the search
    now = clock if clock is not None else (lambda: 0.0)
    t0 = now()
    omega, lo, hi = tracking_band(ev, G)
    feasible = bool(np.all(lo <= hi))
    llo, lhi = np.log10(lo), np.log10(hi)
    mid = 0.5 * (llo + lhi)
    # aim strictly inside: shrink the band by a quarter of its width, at most 0.05 dB per side
    inset = np.clip(0.25 * (lhi - llo), 0.0, 0.05 / 20)
    llo, lhi = llo + inset, lhi - inset
    lwr = (np.log10(omega.min()) - 1, np.log10(omega.max()) + 1)
    g0 = float(np.median(mid))
    structures = [(n_p, n_z) for total in range(2 * n_p_max + 1) for n_p in range(n_p_max + 1)
                  for n_z in range(min(n_p, n_z_max) + 1) if n_p + n_z == total]
    best = None
    for n_p, n_z in structures:
        def cost(x, n_p=n_p, n_z=n_z):
            lf = _log_mag(x, n_p, n_z, omega)
            v = np.maximum(lf - lhi, 0) + np.maximum(llo - lf, 0)
            out = 1e4 * np.sum(v * v, axis=-1) + 1e-3 * np.mean((lf - mid) ** 2, axis=-1)
            return float(out) if np.ndim(out) == 0 else out
        bounds = [(g0 - 3, g0 + 3)] + [lwr] * (n_p + n_z)
        res = differential_evolution(cost, bounds, seed=seed, maxiter=maxiter, popsize=15, tol=1e-12,
                                     polish=True, vectorized=True, updating="deferred",
                                     callback=lambda *a, **k: clock is not None and now() - t0 > tlim)
        F = _zpk(res.x, n_p, n_z)
        check = recheck_prefilter(ev, G, F)
        cand = (not check["ok"], -check["margin_db"], F, (n_p, n_z), check)
        if best is None or cand[:2] < best[:2]:
            best = cand
        if check["ok"] or (clock is not None and now() - t0 > tlim):
            break
    _, _, F, (n_p, n_z), check = best
    msg = "re-check passed" if check["ok"] else (
        "no prefilter found that passes the re-check" +
        ("" if feasible else " (the controller does not meet the tracking spread bound everywhere)"))
    return {"prefilter": F.to_json(), "prefilter_zpk": F, "structure": {"n_poles": n_p, "n_zeros": n_z},
            "band_feasible": feasible, "recheck": check,
            "elapsed_s": now() - t0 if clock else None, "message": msg}
