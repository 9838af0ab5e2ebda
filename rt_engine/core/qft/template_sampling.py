"""Sampling the boundary of a template: edges of the parameter box refined adaptively, folds on
its 2-D faces, window-tangency points, thinning per frequency (helpers of :mod:`.template`).

Distances are measured in the log plane of P, in dB: (20/ln 10)·|Δ ln P| — magnitude steps in
dB and phase steps in the same unit (1 dB ≡ 6.6°): the conformal metric of the Nichols plane, in
which the specs' forbidden shapes are round.
"""

from __future__ import annotations

import itertools

import numba
import numpy as np

__all__ = ["Box", "box_edges", "refine_edges", "thin", "edge_response", "face_folds",
           "interior_fold_warning", "affine", "tangency_points", "zero_in_hull", "nichols_step",
           "strictly_inside_loops"]

_DB = 20.0 / np.log(10.0)


def zero_in_hull(vals: np.ndarray) -> np.ndarray:
    """Whether 0 is strictly inside the convex hull of each row of complex points (last axis)."""
    ang = np.sort(np.angle(vals), axis=-1)
    gaps = np.diff(ang, axis=-1)
    wrap = 2 * np.pi - (ang[..., -1] - ang[..., 0])
    widest = np.maximum(gaps.max(axis=-1) if gaps.shape[-1] else 0.0, wrap)
    scale = np.abs(vals).max(axis=-1)
    on_zero = np.any(np.abs(vals) <= 1e-14 * np.maximum(scale, 1e-300)[..., None], axis=-1)
    return (widest < np.pi - 1e-9) | on_zero


def nichols_step(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Vector from a to b in the log plane, in dB: (20/ln 10)·ln(b/a), elementwise.

    Real part: the magnitude step in dB; imaginary part: the phase step in the same unit
    (1 dB ≡ 6.6°). This is the conformal metric of the Nichols plane — the one in which the
    specs' forbidden shapes are round — so one tolerance means the same in both directions."""
    with np.errstate(all="ignore"):
        return np.log(b / a) * _DB


class Box:
    """One box of interval parameters with the discrete parameters fixed (one combination)."""

    def __init__(self, plant, intervals: list, fixed: dict):
        self.plant, self.intervals, self.fixed = plant, intervals, fixed
        self.n = len(intervals)

    def values(self, U: np.ndarray) -> dict:
        """Parameter arrays at unit coordinates U, shape (M, n)."""
        m = U.shape[0]
        out = {k: np.full(m, v) for k, v in self.fixed.items()}
        for j, p in enumerate(self.intervals):
            out[p.name] = p.at(U[:, j])
        return out

    def response(self, U: np.ndarray, omegas: np.ndarray) -> np.ndarray:
        return self.plant.response_at(self.values(U), omegas)


def box_edges(n: int):
    """Every edge of the unit n-cube: (dim, corner) with corner the fixed 0/1 coordinates."""
    out = []
    for i in range(n):
        for bits in itertools.product((0.0, 1.0), repeat=n - 1):
            corner = np.insert(np.array(bits, dtype=float), i, 0.0)
            out.append((i, corner))
    return out


def refine_edges(boxes, omegas, opts):
    """Adaptive sampling of every edge of every box; returns per-edge (box, dim, corner, u, P)."""
    edges = []
    for b_i, box in enumerate(boxes):
        for dim, corner in box_edges(box.n):
            edges.append({"box": b_i, "dim": dim, "corner": corner, "u": np.linspace(0, 1, opts.initial)})
    for e in edges:
        e["P"] = edge_response(boxes, e, e["u"], omegas)
    total = sum(e["u"].size for e in edges)
    converged, err, spacing = True, 0.0, 0.0
    while edges:
        err, spacing = 0.0, 0.0
        splits = []
        for k, e in enumerate(edges):
            um = 0.5 * (e["u"][:-1] + e["u"][1:])
            Pm = edge_response(boxes, e, um, omegas)
            Pa, Pb = e["P"][:, :-1], e["P"][:, 1:]
            wb = nichols_step(Pa, Pb)
            dev = np.abs(nichols_step(Pa, Pm) - 0.5 * wb).max(axis=0)
            gap = np.abs(wb).max(axis=0)
            err = max(err, float(dev.max()) if dev.size else 0.0)
            spacing = max(spacing, float(gap.max()) if gap.size else 0.0)
            bad = ((dev > opts.tol) | (gap > opts.max_spacing)) & (np.diff(e["u"]) > 1e-9)
            if bad.any():
                splits.append((k, um[bad], Pm[:, bad]))
        n_new = sum(s[1].size for s in splits)
        if n_new == 0:
            break
        if total + n_new > opts.max_points:
            converged = False
            break
        for k, um, Pm in splits:
            e = edges[k]
            u = np.concatenate([e["u"], um])
            P = np.concatenate([e["P"], Pm], axis=1)
            o = np.argsort(u, kind="stable")
            e["u"], e["P"] = u[o], P[:, o]
        total += n_new
    return edges, converged, err, spacing


def thin(P: np.ndarray, tol: float, h: float) -> np.ndarray:
    """Indices of a sub-polyline of the points P (one frequency, along an edge) that keeps
    every dropped point within ``tol`` of its chord and neighbours at most ``h`` apart
    (greedy: each kept point reaches as far as it can)."""
    P = np.asarray(P, dtype=complex)
    if P.size <= 2:
        return np.arange(P.size)
    with np.errstate(all="ignore"):
        z = np.log(P / P[0]) * _DB
    z = z.real + 1j * np.unwrap(z.imag / _DB) * _DB        # continuous along the edge
    return _thin_kernel(z.real.copy(), z.imag.copy(), float(tol), float(h))


@numba.njit(cache=True)
def _thin_kernel(x, y, tol, h):
    m = x.size
    keep = np.empty(m, np.int64)
    keep[0] = 0
    n = 1
    a = 0
    j = 1
    while j < m:
        cx, cy = x[j] - x[a], y[j] - y[a]
        c2 = cx * cx + cy * cy
        bad = j > a + 1 and c2 > h * h
        if not bad and j > a + 1:
            for i in range(a + 1, j):
                wx, wy = x[i] - x[a], y[i] - y[a]
                t = (wx * cx + wy * cy) / max(c2, 1e-300)
                t = min(max(t, 0.0), 1.0)
                dx, dy = wx - t * cx, wy - t * cy
                if dx * dx + dy * dy > tol * tol:
                    bad = True
                    break
        if bad:
            keep[n] = j - 1
            n += 1
            a = j - 1
            continue
        j += 1
    if keep[n - 1] != m - 1:
        keep[n] = m - 1
        n += 1
    return keep[:n].copy()


def edge_response(boxes, e, u, omegas):
    box = boxes[e["box"]]
    U = np.repeat(e["corner"][None, :], u.size, axis=0)
    U[:, e["dim"]] = u
    return box.response(U, omegas)


def face_folds(box: Box, omegas: np.ndarray, g: int = 9):
    """Fold points on the 2-D faces of a box: sign changes of the Jacobian determinant of the
    Nichols map, located by bisection along grid lines. Returns unit coordinates (M, n)."""
    n = box.n
    found = []
    if n < 2:
        return np.zeros((0, n)), 0
    n_faces_with_folds = 0
    for i, j in itertools.combinations(range(n), 2):
        others = [k for k in range(n) if k not in (i, j)]
        for bits in itertools.product((0.0, 1.0), repeat=len(others)):
            base = np.zeros(n)
            base[others] = bits

            def det(ui, uj, base=base, i=i, j=j):
                return _jac_det(box, omegas, base, i, j, ui, uj)

            pts = _fold_crossings(det, g)
            if pts.size == 0:
                continue
            n_faces_with_folds += 1
            pts = _fold_crossings(det, 4 * g + 1)       # denser along a fold curve once one is seen
            U = np.repeat(base[None], pts.shape[0], axis=0)
            U[:, i], U[:, j] = pts[:, 0], pts[:, 1]
            found.append(U)
    return (np.concatenate(found) if found else np.zeros((0, n))), n_faces_with_folds


def _jac_det(box, omegas, base, i, j, ui, uj, h=1e-5):
    """Normalised Jacobian determinant sin∠(∂log P/∂u_i, ∂log P/∂u_j) per point and frequency."""
    ui, uj = np.atleast_1d(ui), np.atleast_1d(uj)
    m = ui.size

    def at(di, dj):
        U = np.repeat(base[None], m, axis=0)
        U[:, i] = np.clip(ui + di, 0, 1)
        U[:, j] = np.clip(uj + dj, 0, 1)
        return box.response(U, omegas)
    with np.errstate(all="ignore"):
        zi = np.log(at(h, 0) / at(-h, 0))
        zj = np.log(at(0, h) / at(0, -h))
        d = (np.conj(zi) * zj).imag / (np.abs(zi) * np.abs(zj))
    return np.where(np.isfinite(d), d, 0.0)                # (F, m)


def _fold_crossings(det, g: int) -> np.ndarray:
    """Points (ui, uj) where det changes sign between neighbouring grid nodes (any frequency).

    The two axes get g and g + 2 nodes, so that a fold along a diagonal of the face (a map
    symmetric in its two parameters) does not run through the nodes themselves."""
    ui_grid, uj_grid = np.linspace(0, 1, g), np.linspace(0, 1, g + 2)
    UI, UJ = np.meshgrid(ui_grid, uj_grid, indexing="ij")
    D = det(UI.ravel(), UJ.ravel()).reshape(-1, g, g + 2)      # (F, g, g + 2)
    sig = np.where(np.abs(D) > 1e-9, np.sign(D), 0.0)
    pts = []
    for f in range(D.shape[0]):
        s = sig[f]
        if not (s > 0).any() or not (s < 0).any():
            continue
        for axis in (0, 1):
            a = s[:-1, :] if axis == 0 else s[:, :-1]
            b = s[1:, :] if axis == 0 else s[:, 1:]
            for p, q in zip(*np.nonzero(a * b < 0), strict=True):
                lo = np.array([ui_grid[p], uj_grid[q]])
                hi = lo + (np.array([ui_grid[1], 0.0]) if axis == 0 else np.array([0.0, uj_grid[1]]))
                s_lo = a[p, q]
                for _ in range(30):
                    mid = 0.5 * (lo + hi)
                    v = det(mid[:1], mid[1:])[f, 0]
                    if np.sign(v) == s_lo:
                        lo = mid
                    else:
                        hi = mid
                pts.append(0.5 * (lo + hi))
    return np.array(pts) if pts else np.zeros((0, 2))


def interior_fold_warning(box: Box, omegas: np.ndarray) -> bool:
    """For three or more interval parameters: a Jacobian of rank < 2 somewhere inside the box
    (relative second singular value < 1e-3 on a 5ⁿ grid) means a fold may bound the template."""
    if box.n < 3:
        return False
    u = np.linspace(0.1, 0.9, 5)
    U = np.array(list(itertools.product(u, repeat=box.n)))
    h = 1e-5
    cols = []
    base = box.response(U, omegas)
    for k in range(box.n):
        Uh = U.copy()
        Uh[:, k] += h
        with np.errstate(all="ignore"):
            z = np.log(box.response(Uh, omegas) / base) / h
        cols.append(np.stack([z.real, z.imag], axis=-1))       # (F, M, 2)
    J = np.stack(cols, axis=-1)                                 # (F, M, 2, n)
    s = np.linalg.svd(np.nan_to_num(J), compute_uv=False)
    with np.errstate(all="ignore"):
        rel = s[..., 1] / s[..., 0]
    return bool(np.nanmin(rel) < 1e-3) if rel.size else False


def affine(box: Box, rng) -> bool:
    """Whether every coefficient is affine in the box's interval parameters (checked numerically,
    in parameter values: a log-spaced parameter is still affine if it enters linearly)."""
    if box.n == 0:
        return True
    V = np.array(list(itertools.product((0.0, 1.0), repeat=box.n)))
    R = rng.uniform(0, 1, (6, box.n))

    def lin(U):        # parameter values scaled linearly to [0, 1]
        vals = box.values(U)
        return np.stack([(vals[p.name] - p.lo) / (p.hi - p.lo) for p in box.intervals], axis=1)
    nv, dv = box.plant.coeffs_at(box.values(V))
    nr, dr = box.plant.coeffs_at(box.values(R))
    X = np.hstack([np.ones((V.shape[0], 1)), lin(V)])
    Xr = np.hstack([np.ones((R.shape[0], 1)), lin(R)])
    for cv, cr in ((nv, nr), (dv, dr)):
        coef, *_ = np.linalg.lstsq(X, cv.T, rcond=None)
        scale = max(float(np.abs(cv).max()), 1e-300)
        if np.abs(Xr @ coef - cr.T).max() > 1e-9 * scale:
            return False
    return True


def tangency_points(boxes, edges, omegas, specs, psi, P0, min_extent_db: float = 0.01):
    """Insert, on every edge, the points where a spec's phase window edge crosses a grid phase.

    A template point's forbidden disc is met by the phase ray ψ only for |ψ − β| < α (bounds.py,
    ``phase_windows``); at |ψ − β| = α the ray is tangent to it, and the bound's edge at that
    phase depends on the point like √(α − |ψ − β|) — infinitely sensitive. So the boundary points
    where β ± α equals a grid phase are found (bisection along the edge, all at once) and kept at
    that frequency. Discs too small to matter (extent along the ray ≈ 17.4·sin α dB below
    ``min_extent_db``) and tracking specs (pairs of points) are not treated.
    """
    from rt_engine.core.qft.bounds import phase_windows, spec_constraints

    two_pi = 2 * np.pi
    psi_u = np.unique(np.mod(np.asarray(psi, dtype=float), two_pi))
    step = float(np.min(np.diff(psi_u))) if psi_u.size > 1 else two_pi
    base = float(psi_u[0])
    for e in edges:
        e["keep"] = np.zeros((omegas.size, e["u"].size), bool)
    pending = {}
    for f, omega in enumerate(omegas):
        p0 = abs(P0[f])
        for spec in specs:
            if spec.type == "tracking":
                continue
            w = float(spec.weight(np.array([omega]))[0])

            def sides(P, spec=spec, w=w, f=f, p0=p0):
                A, C, z = spec_constraints(spec.type, np.abs(P) / p0, np.angle(P) - np.angle(P0[f]), p0, w)
                win, _, beta, alpha = phase_windows(A, C, z)
                win &= 17.4 * np.sin(np.minimum(alpha, np.pi / 2)) >= min_extent_db
                return win, beta - alpha, beta + alpha
            rows = []                                   # (edge, ua, ub, target, side, sign at ua)
            for k, e in enumerate(edges):
                win, lo_side, hi_side = sides(e["P"][f])
                for side_i, ang in enumerate((lo_side, hi_side)):
                    a, b = ang[:-1], ang[1:]
                    d = (b - a + np.pi) % two_pi - np.pi
                    ok = win[:-1] & win[1:] & (np.abs(d) < np.pi / 2)
                    lo_a = np.minimum(a, a + d)
                    k0 = np.ceil((lo_a - base) / step)
                    k1 = np.floor((lo_a + np.abs(d) - base) / step)
                    for seg in np.flatnonzero(ok & (k1 >= k0)):
                        for kk in np.arange(k0[seg], k1[seg] + 1):
                            target = base + kk * step
                            ga = (a[seg] - target + np.pi) % two_pi - np.pi
                            rows.append((k, e["u"][seg], e["u"][seg + 1], target, side_i, np.sign(ga)))
            if not rows:
                continue
            R = np.array(rows)
            ek, ua, ub, target, side, sga = R[:, 0].astype(int), R[:, 1], R[:, 2], R[:, 3], R[:, 4], R[:, 5]
            for _ in range(36):
                um = 0.5 * (ua + ub)
                P = points_response(boxes, edges, ek, um, omegas[f:f + 1])[0]
                _, sl, sh = sides(P)
                g = (np.where(side == 0, sl, sh) - target + np.pi) % two_pi - np.pi
                same = np.sign(g) == sga
                ua = np.where(same, um, ua)
                ub = np.where(same, ub, um)
            for k in np.unique(ek):
                pending.setdefault(k, []).append((f, 0.5 * (ua + ub)[ek == k]))
    n_added = 0
    for k, items in pending.items():
        e = edges[k]
        um = np.concatenate([x[1] for x in items])
        fs = np.concatenate([np.full(x[1].size, x[0]) for x in items])
        Pm = edge_response(boxes, e, um, omegas)
        keep_new = np.zeros((omegas.size, um.size), bool)
        keep_new[fs, np.arange(um.size)] = True
        u = np.concatenate([e["u"], um])
        o = np.argsort(u, kind="stable")
        e["u"] = u[o]
        e["P"] = np.concatenate([e["P"], Pm], axis=1)[:, o]
        e["keep"] = np.concatenate([e["keep"], keep_new], axis=1)[:, o]
        n_added += um.size
    return n_added


def points_response(boxes, edges, ek, u, omegas):
    """P at parameter u along edges ``ek`` (one u per row), shape (F, M)."""
    out = np.empty((omegas.size, u.size), dtype=complex)
    for b_i in {edges[k]["box"] for k in np.unique(ek)}:
        sel = np.array([edges[k]["box"] == b_i for k in ek])
        U = np.stack([edges[k]["corner"] for k in ek[sel]]).astype(float)
        dims = np.array([edges[k]["dim"] for k in ek[sel]])
        U[np.arange(U.shape[0]), dims] = u[sel]
        out[:, sel] = boxes[b_i].response(U, omegas)
    return out



def strictly_inside_loops(px, py, x, y, margin):
    """Whether each point (px = ∠t in rad, py = ln|t|) is inside the closed polygon (x, y) of the
    log plane (x unwrapped, x[-1] = x[0]) by the even–odd rule and farther than ``margin`` from
    its every edge; the phase is tried at every 2π shift that falls within the polygon's span."""
    px, py = np.asarray(px, float), np.asarray(py, float)
    x_min, x_max = float(x.min()), float(x.max())
    reps, owner = [], []
    rep = px - 2 * np.pi * np.floor((px - x_min) / (2 * np.pi))       # the representative >= x_min
    while True:
        ok = rep <= x_max
        if not ok.any():
            break
        reps.append(rep[ok])
        owner.append(np.flatnonzero(ok))
        rep = rep + 2 * np.pi
    out = np.zeros(px.size, bool)
    if not reps:
        return out
    qx, qi = np.concatenate(reps), np.concatenate(owner)
    qy = py[qi]
    o = np.argsort(qy, kind="stable")
    hit = _inside_sweep(qx[o], qy[o], np.ascontiguousarray(x, dtype=float),
                        np.ascontiguousarray(y, dtype=float), float(margin))
    out[qi[o][hit]] = True
    return out


@numba.njit(cache=True)
def _inside_sweep(qx, qy, x, y, margin):
    """Even–odd parity and nearness (< margin) of query points sorted by qy, per polygon edge
    only over the points within its y-range: O(points × crossings), not points × edges."""
    m = qx.size
    parity = np.zeros(m, np.bool_)
    near = np.zeros(m, np.bool_)
    m2 = margin * margin
    for k in range(x.size - 1):
        xa, ya, xb, yb = x[k], y[k], x[k + 1], y[k + 1]
        y_lo = min(ya, yb)
        y_hi = max(ya, yb)
        i0 = np.searchsorted(qy, y_lo - margin)
        i1 = np.searchsorted(qy, y_hi + margin, side="right")
        dx, dy = xb - xa, yb - ya
        l2 = dx * dx + dy * dy
        for i in range(i0, i1):
            yy = qy[i]
            pp = qx[i]
            if (ya > yy) != (yb > yy):
                xc = xa + (yy - ya) * dx / dy
                if pp < xc:
                    parity[i] = not parity[i]
            tt = ((pp - xa) * dx + (yy - ya) * dy) / l2 if l2 > 0 else 0.0
            tt = min(max(tt, 0.0), 1.0)
            ex, ey = pp - xa - tt * dx, yy - ya - tt * dy
            if ex * ex + ey * ey <= m2:
                near[i] = True
    return parity & ~near
