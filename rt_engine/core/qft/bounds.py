"""Horowitz–Sidi bounds in closed form (the quadratic inequality in |L0|).

The unknown is the nominal loop L0 = G·P0 at one frequency: magnitude ℓ = |L0| on a grid of
phases ψ0 = ∠L0. A template point P_i = P0·r_i·e^{jΔθ_i} then gives L_i = ℓ r_i e^{j(ψ0+Δθ_i)},
and every spec turns into ``A ℓ² + B ℓ + C ≥ 0`` (c_i = cos(ψ0 + Δθ_i), p0 = |P0|):

=====================  ====================  ===============  ==============
spec                   A                     B                C
=====================  ====================  ===============  ==============
stability/noise (W)    r²(W² − 1)            2W² r c          W²
sensitivity (W)        W² r²                 2W² r c          W² − 1
input dist. (W)        W² r²                 2W² r c          W² − p0² r²
control effort (W)     W² r² − 1/p0²         2W² r c          W²
tracking (δ=W6b/W6a)   r_i²r_k²(δ² − 1)      2r_i r_k(δ² r_k c_i − r_i c_k)   δ² r_k² − r_i²
=====================  ====================  ===============  ==============

(tracking: one inequality per ordered pair (i, k) of template points). Each inequality gives at
most two forbidden open ℓ-intervals; the allowed set per phase is the complement of their union,
found without argsort: with the interval starts and ends sorted *separately*, the gaps of the
union are exactly (end_(k), start_(k+1)) where end_(k) < start_(k+1).
"""

from __future__ import annotations

import numpy as np

from rt_engine.core.qft.plant import DesignError

__all__ = ["phase_grid", "relative_template", "spec_constraints", "spec_quadratic", "forbidden_intervals",
           "allowed_from_forbidden", "compute_bounds", "allowed_at", "margin_db", "remove_spurious_gaps",
           "allowed_all_at", "subtract_intervals"]


def phase_grid(step_deg: float = 1.0) -> np.ndarray:
    """Nominal-loop phases from 0 down to −360° (inclusive) in ``step_deg`` steps."""
    if not np.isfinite(step_deg) or step_deg <= 0 or step_deg > 90:
        raise DesignError(f"phase_step_deg: must be in (0, 90], got {step_deg}")
    n = int(round(360.0 / step_deg))
    return -np.linspace(0.0, 360.0, n + 1)


def relative_template(P: np.ndarray, P0: complex) -> tuple[np.ndarray, np.ndarray]:
    """Template relative to the nominal: (r_i = |P_i|/|P0|, Δθ_i = ∠P_i − ∠P0 in rad)."""
    return np.abs(P) / abs(P0), np.angle(P) - np.angle(P0)


def spec_constraints(spec_type: str, r: np.ndarray, dth: np.ndarray, p0: float, w: float,
                     w_lower: float | None = None):
    """Phase-independent form of a spec at one frequency: ``A``, ``C`` and the complex ``z``.

    The inequality is ``A ℓ² + Re(e^{jψ0} z) ℓ + C ≥ 0`` for each constraint (one per template
    point; one per ordered pair of points for tracking).

    Parameters
    ----------
    spec_type : str
        A spec type.
    r, dth : ndarray, shape (N,)
        Relative template (see :func:`relative_template`).
    p0 : float
        |P0| at this frequency.
    w, w_lower : float
        Weight at this frequency (tracking: upper W6b and lower W6a).

    Returns
    -------
    A, C : ndarray, shape (M,)
    z : ndarray of complex, shape (M,)
    """
    from rt_engine.core.qft.specs import SAME_BOUNDS_AS

    spec_type = SAME_BOUNDS_AS.get(spec_type, spec_type)
    if spec_type == "tracking":
        delta2 = (w / w_lower) ** 2
        ri, rk = r[:, None], r[None, :]
        ei, ek = np.exp(1j * dth)[:, None], np.exp(1j * dth)[None, :]
        A = ri**2 * rk**2 * (delta2 - 1.0)
        z = 2.0 * ri * rk * (delta2 * rk * ei - ri * ek)
        C = delta2 * rk**2 - ri**2 + 0.0 * ri
        return A.ravel(), C.ravel(), z.ravel()
    w2 = w * w
    z = 2.0 * w2 * r * np.exp(1j * dth)
    if spec_type in ("stability", "noise"):
        A, C = r**2 * (w2 - 1.0), np.full_like(r, w2)
    elif spec_type == "sensitivity":
        A, C = w2 * r**2, np.full_like(r, w2 - 1.0)
    elif spec_type == "input_disturbance":
        A, C = w2 * r**2, w2 - (p0 * r) ** 2
    elif spec_type == "control_effort":
        A, C = w2 * r**2 - 1.0 / p0**2, np.full_like(r, w2)
    else:
        raise DesignError(f"spec type: unknown {spec_type!r}")
    return A, C, z


def spec_quadratic(spec_type: str, psi: np.ndarray, r: np.ndarray, dth: np.ndarray, p0: float,
                   w: float, w_lower: float | None = None):
    """Coefficients (A, B, C) of ``A ℓ² + B ℓ + C ≥ 0`` on the (phase × constraint) grid.

    Parameters
    ----------
    spec_type, r, dth, p0, w, w_lower
        As for :func:`spec_constraints`.
    psi : ndarray, shape (Q,)
        Nominal loop phases (rad).

    Returns
    -------
    tuple of ndarray, each shape (Q, M)
    """
    A, C, z = spec_constraints(spec_type, r, dth, p0, w, w_lower)
    B = np.real(np.exp(1j * psi)[:, None] * z[None, :])
    return np.broadcast_to(A, B.shape), B, np.broadcast_to(C, B.shape)


def forbidden_intervals(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Forbidden open ℓ-intervals of ``A ℓ² + B ℓ + C ≥ 0`` on ℓ > 0 (two per inequality).

    Returns
    -------
    lo, hi : ndarray, shape (..., 2M)
        Interval ends; an empty interval has lo = hi = +inf.
    """
    inf = np.inf
    with np.errstate(all="ignore"):
        disc = B * B - 4.0 * A * C
        sq = np.sqrt(np.maximum(disc, 0.0))
        q = -0.5 * (B + np.where(B >= 0, sq, -sq))
        r1, r2 = q / A, C / q                      # numerically stable roots
        rmin, rmax = np.fmin(r1, r2), np.fmax(r1, r2)
        lin = -C / B                               # root when A == 0
    pos, neg, zero = A > 0, A < 0, A == 0
    real = disc > 0
    # first forbidden interval
    lo1 = np.full(A.shape, inf)
    hi1 = np.full(A.shape, inf)
    m = pos & real                                 # forbidden (rmin, rmax)
    lo1 = np.where(m, np.maximum(rmin, 0.0), lo1)
    hi1 = np.where(m, rmax, hi1)
    m = neg & real                                 # allowed [rmin, rmax]: forbid (0, rmin)
    lo1 = np.where(m, 0.0, lo1)
    hi1 = np.where(m, np.maximum(rmin, 0.0), hi1)
    m = neg & ~real                                # nothing allowed
    lo1 = np.where(m, 0.0, lo1)
    hi1 = np.where(m, inf, hi1)
    m = zero & (B > 0)                             # allowed ℓ >= -C/B
    lo1 = np.where(m, 0.0, lo1)
    hi1 = np.where(m, np.maximum(lin, 0.0), hi1)
    m = zero & (B == 0) & (C < 0)
    lo1 = np.where(m, 0.0, lo1)
    hi1 = np.where(m, inf, hi1)
    # second forbidden interval
    lo2 = np.full(A.shape, inf)
    hi2 = np.full(A.shape, inf)
    m = neg & real                                 # forbid (rmax, inf)
    lo2 = np.where(m, np.maximum(rmax, 0.0), lo2)
    m = zero & (B < 0)                             # allowed ℓ <= -C/B
    lo2 = np.where(m, np.maximum(lin, 0.0), lo2)
    lo = np.concatenate([lo1, lo2], axis=-1)
    hi = np.concatenate([hi1, hi2], axis=-1)
    empty = ~(hi > lo)
    lo = np.where(empty, inf, lo)
    hi = np.where(empty, inf, hi)
    return lo, hi


def allowed_from_forbidden(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Allowed closed ℓ-intervals: the complement on (0, ∞) of the union of forbidden intervals.

    Parameters
    ----------
    lo, hi : ndarray, shape (Q, M)
        Forbidden open intervals (empty ones: lo = hi = inf).

    Returns
    -------
    a_lo, a_hi : ndarray, shape (Q, K)
        Allowed intervals per phase, ascending, NaN-padded; a_hi may be +inf.
    """
    q = lo.shape[0]
    slo = np.sort(lo, axis=1)
    n_real = np.sum(np.isfinite(lo), axis=1)
    hi_f = np.where(np.isfinite(lo), hi, -np.inf)  # empties must not raise the running maximum
    shi = np.sort(hi_f, axis=1)
    # the k-th smallest end among the real intervals: shift the -inf padding away
    m = lo.shape[1]
    idx = np.arange(m)[None, :] + (m - n_real)[:, None]
    shi = np.take_along_axis(shi, np.minimum(idx, m - 1), axis=1)
    starts = np.concatenate([np.zeros((q, 1)), shi], axis=1)          # gap k starts at end_(k)
    ends = np.concatenate([slo, np.full((q, 1), np.inf)], axis=1)     # ... and ends at start_(k+1)
    k = np.arange(m + 1)[None, :]
    valid = (k <= n_real[:, None]) & (ends > starts)
    valid[:, 0] &= ends[:, 0] > 0
    # a closing end equal to +inf leaves no room after it
    valid &= np.isfinite(starts)
    ends = np.where(k == n_real[:, None], np.inf, ends)
    counts = valid.sum(axis=1)
    kmax = max(int(counts.max()) if q else 0, 1)
    order = np.argsort(~valid, axis=1, kind="stable")[:, :kmax]
    a_lo = np.take_along_axis(starts, order, axis=1)
    a_hi = np.take_along_axis(ends, order, axis=1)
    keep = np.take_along_axis(valid, order, axis=1)
    return np.where(keep, a_lo, np.nan), np.where(keep, a_hi, np.nan)


def _weights(spec, omega):
    w = float(spec.weight(np.array([omega]))[0])
    wl = float(spec.lower(np.array([omega]))[0]) if spec.lower is not None else None
    return w, wl


def _own(x, i):
    """Spec i's share of r or dth: a list holds one array per spec, an array is shared."""
    return x[i] if isinstance(x, list) else x


def _bounds_numpy(specs, omega, psi, r, dth, p0):
    per, all_lo, all_hi = [], [], []
    for i, spec in enumerate(specs):
        A, B, C = spec_quadratic(spec.type, psi, _own(r, i), _own(dth, i), p0, *_weights(spec, omega))
        lo, hi = forbidden_intervals(A, B, C)
        per.append(allowed_from_forbidden(lo, hi))
        all_lo.append(lo)
        all_hi.append(hi)
    combined = allowed_from_forbidden(np.concatenate(all_lo, axis=1), np.concatenate(all_hi, axis=1)) \
        if len(specs) > 1 else per[0]
    return combined, per


def _bounds_numba_sort(specs, omega, psi, r, dth, p0):
    """The first fused kernel (sorts every phase's interval ends); kept as a benchmark reference."""
    from rt_engine.core.qft._kernel import bounds_kernel

    A, C, z, group = _stacked_constraints(specs, omega, r, dth, p0)
    cpsi, spsi = np.cos(psi), np.sin(psi)
    kmax = 8
    while True:
        g_lo, g_hi, counts = bounds_kernel(cpsi, spsi, A, C, z.real.copy(), z.imag.copy(), group,
                                           len(specs), kmax)
        need = int(counts.max()) if counts.size else 0
        if need <= kmax:
            break
        kmax = need
    return _split(g_lo, g_hi, counts, len(specs))


def _stacked_constraints(specs, omega, r, dth, p0):
    parts = [spec_constraints(s.type, _own(r, i), _own(dth, i), p0, *_weights(s, omega))
             for i, s in enumerate(specs)]
    A = np.concatenate([p[0] for p in parts]).astype(float)
    C = np.concatenate([p[1] for p in parts]).astype(float)
    z = np.concatenate([p[2] for p in parts]).astype(complex)
    group = np.concatenate([np.full(p[0].size, i, dtype=np.int64) for i, p in enumerate(parts)])
    return A, C, z, group


def _split(g_lo, g_hi, counts, n):
    ks = [max(int(c.max()), 1) for c in counts]
    per = [(g_lo[i, :, :ks[i]], g_hi[i, :, :ks[i]]) for i in range(n)]
    return (g_lo[n, :, :ks[n]], g_hi[n, :, :ks[n]]), per


_WINDOW_MARGIN = 1e-6     # rad added to every phase window (the windowing must only ever over-select)


def phase_windows(A, C, z):
    """Split constraints into phase-windowed ones and ones solved at every phase.

    ``A ℓ² + Re(e^{jψ} z) ℓ + C ≥ 0`` with A > 0, C > 0 forbids the open disc
    |λ − c| < R of the λ = ℓe^{jψ} plane, c = −conj(z)/(2A), R² = |z|²/(4A²) − C/A, which does not
    contain the origin; the ray at phase ψ meets it only for |ψ − arg c| < α, cos α = √(4AC)/|z|.
    When |z|² ≤ 4AC the constraint never forbids anything (dropped).

    Returns
    -------
    win, always : ndarray of bool
        Windowed constraints and those solved at every phase (the rest are dropped).
    beta, alpha : ndarray
        Window centre in [0, 2π) and half-width (with a 1e-6 rad margin), per constraint.
    """
    zz = z.real ** 2 + z.imag ** 2
    four_ac = 4.0 * A * C
    win = (A > 0) & (C > 0)
    drop = win & (zz <= four_ac)
    win &= ~drop
    with np.errstate(all="ignore"):
        alpha = np.arccos(np.clip(np.sqrt(np.where(win, four_ac / zz, 0.0)), 0.0, 1.0)) + _WINDOW_MARGIN
    beta = np.mod(np.arctan2(z.imag, -z.real), 2 * np.pi)
    return win, ~win & ~drop, beta, np.where(win, alpha, 0.0)


def _dominated_translates(specs, omega, A, C, z, group, low):
    """The origin-containing sensitivity discs that another point's disc contains (exact).

    For ``sensitivity`` (and ``relative_disturbance``) with W < 1 a point t = r e^{jθ} forbids
    (0, x(ψ)) with ln x(ψ) = g(ψ + θ) − ln r, the same g for every point, and |g'| ≤ K =
    W/√(1 − W²) (g' = sin φ/√(cos²φ + 1/W² − 1)). So point i never has the largest x if some j
    has ln r_i − ln r_j > K·|θ_i − θ_j| (circular): x_j ≥ x_i at every phase. Such i are
    dropped before the kernel (a sweep over the points sorted by θ)."""
    from rt_engine.core.qft.specs import SAME_BOUNDS_AS

    out = np.zeros(A.size, bool)
    for g, spec in enumerate(specs):
        if SAME_BOUNDS_AS.get(spec.type, spec.type) != "sensitivity":
            continue
        w = _weights(spec, omega)[0]
        sel = np.flatnonzero(low & (group == g))
        if w >= 1 or sel.size < 3:
            continue
        k = w / np.sqrt(1.0 - w * w)
        th = np.angle(z[sel])                       # z = 2W²r e^{jθ}
        c = -np.log(np.sqrt(A[sel]) / w)            # −ln r (A = W²r²)
        o = np.argsort(th, kind="stable")
        n = sel.size
        t3 = np.concatenate([th[o] - 2 * np.pi, th[o], th[o] + 2 * np.pi])
        c3 = np.tile(c[o], 3)
        fwd = np.maximum.accumulate(c3 + k * t3)            # best j at or before, seen from the right
        bwd = np.maximum.accumulate((c3 - k * t3)[::-1])[::-1]
        mid = np.arange(n, 2 * n)
        best = np.maximum(fwd[mid - 1] - k * t3[mid], bwd[mid + 1] + k * t3[mid])
        dom = best > c3[mid] + 1e-12 * (1 + np.abs(c3[mid]))
        out[sel[o[dom]]] = True
    return out


def _bounds_numba(specs, omega, psi, r, dth, p0):
    import numba

    from rt_engine.core.qft._kernel import bounds_kernel_fast

    A, C, z, group = _stacked_constraints(specs, omega, r, dth, p0)
    win, always, beta, alpha = phase_windows(A, C, z)
    wi = np.flatnonzero(win)
    wi = wi[np.argsort(beta[wi], kind="stable")]
    bw = beta[wi]
    amax = float(alpha[wi].max()) if wi.size else 0.0
    with np.errstate(all="ignore"):
        cm = np.sqrt(z.real[wi] ** 2 + z.imag[wi] ** 2) / (2 * A[wi])
        k = C[wi] / A[wi]
    geom = np.stack([cm, np.cos(bw), np.sin(bw), cm * cm - k, k], axis=1)
    # the windows in β order, tripled over ±2π, with their geometry alongside (read sequentially)
    wb = np.concatenate([bw - 2 * np.pi, bw, bw + 2 * np.pi])
    wa = np.tile(alpha[wi], 3)
    wgeom = np.ascontiguousarray(np.tile(geom, (3, 1)))
    wgrp = np.tile(group[wi], 3)
    psi_r = np.mod(psi, 2 * np.pi)
    # A > 0 > C: a disc containing the origin, forbidding (0, x(ψ)) at every phase; x(ψ) is at
    # most its value at B = −|z| (inflated by 1e-12 against rounding): walked in that order
    low = always & (A > 0) & (C < 0)
    always &= ~low
    low &= ~_dominated_translates(specs, omega, A, C, z, group, low)
    li = np.flatnonzero(low)
    with np.errstate(all="ignore"):
        zabs = np.sqrt(z.real[li] ** 2 + z.imag[li] ** 2)
        u = (zabs + np.sqrt(zabs * zabs - 4.0 * A[li] * C[li])) / (2.0 * A[li]) * (1 + 1e-12)
    o = np.lexsort((-u, group[li]))
    li, u = li[o].astype(np.int64), u[o]
    low_start = np.searchsorted(group[li], np.arange(len(specs) + 1)).astype(np.int64)
    kmax = 32
    while True:
        g_lo, g_hi, counts = bounds_kernel_fast(psi_r, A, C, z.real.copy(), z.imag.copy(), group, len(specs),
                                                wb, wa, wgeom, wgrp, amax,
                                                np.flatnonzero(always).astype(np.int64),
                                                kmax, li, u, low_start, numba.get_num_threads())
        need = int(counts.max()) if counts.size else 0
        if need <= kmax:
            break
        kmax = need
    return _split(g_lo, g_hi, counts, len(specs))


_METHODS = {"numba": _bounds_numba, "numpy": _bounds_numpy, "numba-sort": _bounds_numba_sort}


def subtract_intervals(a_lo, a_hi, c_lo, c_hi) -> tuple[np.ndarray, np.ndarray]:
    """Allowed intervals (Q, K) minus open forbidden intervals (Q, J), per row; NaN-padded.

    Only the rows that have a forbidden interval are touched (compiled loop)."""
    rows = np.flatnonzero(np.any(~np.isnan(c_lo), axis=1))
    if not rows.size:
        return a_lo, a_hi
    from rt_engine.core.qft._kernel import subtract_kernel

    s_lo, s_hi = subtract_kernel(np.ascontiguousarray(a_lo[rows]), np.ascontiguousarray(a_hi[rows]),
                                 np.ascontiguousarray(c_lo[rows]), np.ascontiguousarray(c_hi[rows]))
    k = max(a_lo.shape[1], int(np.sum(~np.isnan(s_lo), axis=1).max()))
    o_lo = np.full((a_lo.shape[0], k), np.nan)
    o_hi = np.full((a_lo.shape[0], k), np.nan)
    o_lo[:, :a_lo.shape[1]], o_hi[:, :a_lo.shape[1]] = a_lo, a_hi
    o_lo[rows], o_hi[rows] = s_lo[:, :k], s_hi[:, :k]
    return o_lo, o_hi


def remove_spurious_gaps(a_lo: np.ndarray, a_hi: np.ndarray, psi: np.ndarray,
                         critical) -> tuple[np.ndarray, np.ndarray]:
    """Drop the bounded allowed intervals that the continuous template forbids.

    Bounds computed from the template's boundary points are exact except (a) inside the region
    where some plant *inside* the template has L = −1 (docs/qft.md "Exact templates"): there the
    boundary points see nothing wrong and a bounded gap appears — such a gap lies wholly inside or
    wholly outside that region (its edges are forbidden by the boundary points), so its midpoint
    decides; and (b) thin gaps between the forbidden shapes of two neighbouring points, which the
    boundary between them closes: their midpoint is forbidden on a finer boundary.

    Parameters
    ----------
    a_lo, a_hi : ndarray, shape (Q, K)
        Allowed intervals (NaN-padded), as from :func:`compute_bounds`.
    psi : ndarray, shape (Q,)
        Phases (rad).
    critical : callable
        ``critical(L0) -> bool array``: whether the continuous template forbids nominal loop values.
    """
    bounded = np.isfinite(a_lo) & np.isfinite(a_hi) & (a_lo > 0)
    if not bounded.any():
        return a_lo, a_hi
    q, k = np.nonzero(bounded)
    mid = np.sqrt(a_lo[q, k] * a_hi[q, k]) * np.exp(1j * psi[q])
    bad = critical(mid)
    if not bad.any():
        return a_lo, a_hi
    a_lo, a_hi = a_lo.copy(), a_hi.copy()
    a_lo[q[bad], k[bad]] = np.nan
    a_hi[q[bad], k[bad]] = np.nan
    order = np.argsort(np.isnan(a_lo), axis=1, kind="stable")      # keep the rows compact, ascending
    return np.take_along_axis(a_lo, order, axis=1), np.take_along_axis(a_hi, order, axis=1)


def compute_bounds(specs, omegas, P, P0, psi_deg, method: str = "numba", template=None, subsets=None,
                   outline_only: bool = True):
    """Bounds per spec and combined at every design frequency.

    Parameters
    ----------
    specs : list of Spec
    omegas : ndarray, shape (F,)
        Design frequencies (rad/s).
    P : ndarray, shape (F, N)
        Template points.
    P0 : ndarray, shape (F,)
        Nominal plant.
    psi_deg : ndarray, shape (Q,)
        Nominal loop phase grid (deg).
    method : {"numba", "numpy", "numba-sort"}
        The fast compiled kernel (phase windows, block merge), the numpy reference, or the first
        compiled kernel (sorts every phase); all give the same intervals.
    template : ExactTemplate, optional
        With an exact template (boundary points only), the bounded allowed gaps that the
        continuous template forbids (inside it, where a plant has L = −1, or between the shapes
        of neighbouring points) are removed (:func:`remove_spurious_gaps`,
        :meth:`ExactTemplate.forbidden`).
    subsets : list of index arrays, optional
        Per frequency, the template points to use (default: all).
    outline_only : bool
        With an exact template, drop the points that lie inside the template (edges of a box of
        three or more parameters that map inside it, :meth:`ExactTemplate.bound_points`): the
        worst case is on the outline, and the critical region is removed separately.

    Returns
    -------
    list of dict
        Per frequency: ``{"combined": (a_lo, a_hi), "specs": [(a_lo, a_hi), ...]}``: allowed
        closed intervals of ℓ = |L0| (linear), shapes (Q, K), NaN-padded, a_hi may be inf.
    """
    if not specs:
        raise DesignError("specs: need at least one spec")
    fn = _METHODS.get(method)
    if fn is None:
        raise DesignError(f"method: unknown {method!r}; one of {', '.join(_METHODS)}")
    psi = np.radians(np.asarray(psi_deg, dtype=float))
    out = []
    for f, omega in enumerate(omegas):
        idx = np.arange(P.shape[1]) if subsets is None else subsets[f]
        if template is not None and outline_only:
            idx = template.bound_points(f, idx)
        r, dth = relative_template(P[f][idx], P0[f])
        combined, per = fn(specs, omega, psi, r, dth, abs(P0[f]))
        if template is not None:
            cuts = template.critical_cuts(f, psi)

            def exact(b, sp, f=f, omega=omega, cuts=cuts):
                b = subtract_intervals(*b, *cuts)
                return remove_spurious_gaps(*b, psi, lambda L0: template.forbidden(f, sp, omega, P0[f], L0))
            combined = exact(combined, specs)
            per = [exact(b, [s]) for s, b in zip(specs, per, strict=True)]
        out.append({"combined": combined, "specs": per})
    return out


def allowed_at(specs, omega, P, P0, psi_deg: float, template=None, f=None):
    """The exact combined allowed ℓ-intervals at one frequency and one nominal loop phase.

    ``template``/``f``: an exact template and the design frequency's index (critical region and
    spurious gaps removed as in :func:`compute_bounds`).
    """
    r, dth = relative_template(P, P0)
    psi = np.radians(np.atleast_1d(float(psi_deg)))
    (a_lo, a_hi), _ = _bounds_numpy(specs, omega, psi, r, dth, abs(P0))
    if template is not None:
        a_lo, a_hi = subtract_intervals(a_lo, a_hi, *template.critical_cuts(f, psi))
        a_lo, a_hi = remove_spurious_gaps(a_lo, a_hi, psi,
                                          lambda L0: template.forbidden(f, specs, omega, P0, L0))
    return a_lo[0], a_hi[0]


def allowed_all_at(specs, omega, P, P0, psi_deg: float, template=None, f=None):
    """Combined and per-spec allowed ℓ-intervals at one frequency and one phase, in one pass of
    the compiled kernel (exact, as :func:`allowed_at`).

    Returns
    -------
    combined : (a_lo, a_hi)
    per_spec : list of (a_lo, a_hi)
        1-D arrays, NaN-padded.
    """
    r, dth = relative_template(P, P0)
    psi = np.radians(np.atleast_1d(float(psi_deg)))
    combined, per = _bounds_numba(specs, omega, psi, r, dth, abs(P0))
    if template is not None:
        cuts = template.critical_cuts(f, psi)

        def exact(b, sp):
            b = subtract_intervals(*b, *cuts)
            return remove_spurious_gaps(*b, psi, lambda L0: template.forbidden(f, sp, omega, P0, L0))
        combined = exact(combined, specs)
        per = [exact(b, [s]) for s, b in zip(specs, per, strict=True)]
    return (combined[0][0], combined[1][0]), [(b[0][0], b[1][0]) for b in per]


def margin_db(mag_db: float, a_lo: np.ndarray, a_hi: np.ndarray) -> float:
    """Signed distance (dB, along magnitude) from |L0| to the nearest edge of the allowed set.

    Positive inside an allowed interval, negative outside, ``-inf`` if nothing is allowed.
    Edges at ℓ = 0 or ∞ never count as a nearest edge.
    """
    ok = np.isfinite(a_lo) | np.isfinite(a_hi)
    a_lo, a_hi = a_lo[ok], a_hi[ok]
    if a_lo.size == 0:
        return -np.inf
    with np.errstate(divide="ignore"):
        lo_db = np.where(a_lo > 0, 20 * np.log10(np.maximum(a_lo, 1e-300)), -np.inf)
        hi_db = 20 * np.log10(a_hi)
    inside = (mag_db >= lo_db) & (mag_db <= hi_db)
    if np.any(inside):
        k = int(np.argmax(inside))
        with np.errstate(invalid="ignore"):
            d_lo = mag_db - lo_db[k] if np.isfinite(lo_db[k]) else np.inf
            d_hi = hi_db[k] - mag_db if np.isfinite(hi_db[k]) else np.inf
        return float(min(d_lo, d_hi))
    d = np.where(mag_db < lo_db, lo_db - mag_db, mag_db - hi_db)
    return -float(np.min(d))
