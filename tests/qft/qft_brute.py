"""Brute-force helpers for the QFT tests."""

import numpy as np

from rt_engine.core.qft.specs import closed_loop


def brute_allowed(specs, omega, P, P0, psi_deg, ell, rtol=1e-9):
    """Brute force: which |L0| values on a grid satisfy every spec for every template point
    (within a relative ``rtol`` of the weight; negative: by at least that much)."""
    G = ell * np.exp(1j * np.radians(psi_deg)) / P0
    ok = np.ones(ell.size, bool)
    for s in specs:
        w = s.weight(np.array([omega]))[0]
        v = closed_loop(s.type, P[None, :], G[:, None])
        if s.type == "tracking":
            wl = s.lower(np.array([omega]))[0]
            ok &= v.max(axis=1) / v.min(axis=1) <= (w / wl) * (1 + rtol)
        else:
            ok &= np.all(v <= w * (1 + rtol), axis=1)
    return ok


def predicted(a_lo, a_hi, ell):
    pred = np.zeros(ell.size, bool)
    for lo, hi in zip(a_lo, a_hi, strict=True):
        if not np.isnan(lo):
            pred |= (ell >= lo * (1 - 1e-9)) & (ell <= hi * (1 + 1e-9))
    return pred


def assert_bounds_match(specs, omega, P, P0, psi_deg, a_lo, a_hi, ell):
    """Every grid magnitude agrees, except within a relative 1e-6 of an interval edge, or where
    the worst spec value is within a relative 1e-9 of its weight: near |L/(1+L)| -> 1 (a weight
    just under 1, |L0| ~ 1e5) a 1e-9 change of the value moves the edge by more than 1e-6 of |L0|,
    so there the brute force's own tolerance decides, not the bound."""
    ok = brute_allowed(specs, omega, P, P0, psi_deg, ell)
    pred = predicted(a_lo, a_hi, ell)
    bad = ok != pred
    if bad.any():
        on_edge = ok != brute_allowed(specs, omega, P, P0, psi_deg, ell, rtol=-1e-9)
        edges = np.concatenate([a_lo[np.isfinite(a_lo)], a_hi[np.isfinite(a_hi)]])
        near = np.array([on_edge[i] or (np.any(np.abs(ell[i] / edges - 1) < 1e-6) if edges.size else False)
                         for i in np.flatnonzero(bad)])
        assert near.all(), (psi_deg, ell[np.flatnonzero(bad)[~near]][:5], a_lo, a_hi)




DB_GRID = np.arange(-120.0, 120.0, 0.002)


def _masks(a_lo, a_hi, grid_db=DB_GRID):
    """Membership of a dB grid in the allowed intervals of every phase: (Q, G) bool."""
    with np.errstate(divide="ignore"):
        lo = np.where(np.isnan(a_lo), np.inf, 20 * np.log10(np.where(np.isnan(a_lo), 1.0, a_lo)))
        hi = np.where(np.isnan(a_hi), -np.inf, 20 * np.log10(np.where(np.isnan(a_hi), 1.0, a_hi)))
    lo = np.where(np.isnan(a_lo), np.inf, lo)
    hi = np.where(np.isnan(a_hi), -np.inf, hi)
    g = grid_db[None, None, :]
    return np.any((g >= lo[:, :, None]) & (g <= hi[:, :, None]), axis=1)


def _one_sided(x, y, grid_db=DB_GRID):
    """Largest dB distance from a grid point allowed in x but not in y to the nearest y-allowed point."""
    worst = 0.0
    for xr, yr in zip(x, y, strict=True):
        bad = np.flatnonzero(xr & ~yr)
        if not bad.size:
            continue
        ok = np.flatnonzero(yr)
        if not ok.size:
            return np.inf
        k = np.clip(np.searchsorted(ok, bad), 1, ok.size) - 1
        k2 = np.clip(k + 1, 0, ok.size - 1)
        d = np.minimum(np.abs(grid_db[bad] - grid_db[ok[k]]), np.abs(grid_db[bad] - grid_db[ok[k2]]))
        worst = max(worst, float(d.max()))
    return worst


def discrepancy_db(bound, reference):
    """How far two bounds (each ``(a_lo, a_hi)`` of shape (Q, K)) disagree, in dB along magnitude.

    Returns ``(unsafe, conservative)``: the largest distance from a magnitude that ``bound``
    allows but ``reference`` forbids to the reference's allowed set, and the other way round."""
    x, y = _masks(*bound), _masks(*reference)
    return _one_sided(x, y), _one_sided(y, x)
