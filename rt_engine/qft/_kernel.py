"""Compiled (numba) kernel for the closed-form bounds: one fused pass over phases × constraints.

Every spec inequality at one frequency has the form ``A ℓ² + B(ψ) ℓ + C ≥ 0`` with A, C
independent of the phase and ``B(ψ) = bx·cos ψ − by·sin ψ`` (a rotated cosine). The kernel
solves each one in closed form (stable quadratic roots), collects the forbidden open intervals
and computes the gaps of their union per group (spec) and over all groups.
Same mathematics as :mod:`rt_engine.qft.bounds` (the numpy reference), only fused.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["bounds_kernel"]

_INF = np.inf


@numba.njit(cache=True, inline="always")
def _forbid(A, B, C, out_lo, out_hi, n):
    """Append the forbidden ℓ-intervals (ℓ > 0) of A ℓ² + B ℓ + C ≥ 0; return the new count."""
    if A == 0.0:
        if B > 0.0:
            x = -C / B
            if x > 0.0:
                out_lo[n] = 0.0
                out_hi[n] = x
                n += 1
        elif B < 0.0:
            x = max(-C / B, 0.0)
            out_lo[n] = x
            out_hi[n] = _INF
            n += 1
        elif C < 0.0:
            out_lo[n] = 0.0
            out_hi[n] = _INF
            n += 1
        return n
    disc = B * B - 4.0 * A * C
    if disc <= 0.0:
        if A < 0.0 and disc < 0.0:
            out_lo[n] = 0.0
            out_hi[n] = _INF
            n += 1
        elif A < 0.0:                     # a single allowed point: keep it as a degenerate gap
            x = -B / (2.0 * A)
            if x > 0.0:
                out_lo[n] = 0.0
                out_hi[n] = x
                n += 1
            out_lo[n] = max(x, 0.0)
            out_hi[n] = _INF
            n += 1
        return n
    sq = np.sqrt(disc)
    q = -0.5 * (B + sq) if B >= 0.0 else -0.5 * (B - sq)
    r1 = q / A
    r2 = C / q
    rmin = min(r1, r2)
    rmax = max(r1, r2)
    if A > 0.0:
        if rmax > 0.0:
            out_lo[n] = max(rmin, 0.0)
            out_hi[n] = rmax
            n += 1
    else:
        if rmax <= 0.0:
            out_lo[n] = 0.0
            out_hi[n] = _INF
            n += 1
        else:
            if rmin > 0.0:
                out_lo[n] = 0.0
                out_hi[n] = rmin
                n += 1
            out_lo[n] = rmax
            out_hi[n] = _INF
            n += 1
    return n


@numba.njit(cache=True)
def _gaps(lo, hi, n, g_lo, g_hi, kmax):
    """Gaps (allowed closed intervals) of the union of n open intervals on (0, ∞); returns count.

    With the starts and the ends sorted separately, the gaps are (end_(k), start_(k+1)) wherever
    end_(k) < start_(k+1) (end_(0) = 0, start_(n+1) = ∞): the k-th smallest start never exceeds
    the k-th smallest end, so the coverage count vanishes exactly there.
    """
    s = np.sort(lo[:n])
    e = np.sort(hi[:n])
    k = 0
    prev = 0.0
    for i in range(n + 1):
        nxt = s[i] if i < n else _INF
        if nxt > prev:
            if k < kmax:
                g_lo[k] = prev
                g_hi[k] = nxt
            k += 1
        if i < n:
            prev = e[i]
            if prev == _INF:
                break
    return k


@numba.njit(cache=True, parallel=True)
def bounds_kernel(cpsi, spsi, A, C, bx, by, group, n_groups, kmax):
    """Allowed ℓ-intervals per phase for each group and for all groups together.

    Parameters
    ----------
    cpsi, spsi : ndarray, shape (Q,)
        cos and sin of the nominal loop phases.
    A, C, bx, by : ndarray, shape (M,)
        Constraint coefficients (B(ψ) = bx cos ψ − by sin ψ).
    group : ndarray of int, shape (M,)
        Spec index of each constraint (sorted ascending).
    n_groups : int
    kmax : int
        Capacity for gaps per phase.

    Returns
    -------
    g_lo, g_hi : ndarray, shape (n_groups + 1, Q, kmax)
        Gaps; index n_groups is the combined bound.
    counts : ndarray, shape (n_groups + 1, Q)
        Number of gaps (may exceed kmax: then call again with a larger kmax).
    """
    Q = cpsi.size
    M = A.size
    g_lo = np.full((n_groups + 1, Q, kmax), np.nan)
    g_hi = np.full((n_groups + 1, Q, kmax), np.nan)
    counts = np.zeros((n_groups + 1, Q), dtype=np.int64)
    starts = np.zeros(n_groups + 1, dtype=np.int64)
    for j in range(M):
        starts[group[j] + 1] = j + 1
    for gi in range(1, n_groups + 1):
        starts[gi] = max(starts[gi], starts[gi - 1])
    for q in numba.prange(Q):
        lo = np.empty(2 * M)
        hi = np.empty(2 * M)
        glo = np.empty(2 * M)
        ghi = np.empty(2 * M)
        n = 0
        cq = cpsi[q]
        sq = spsi[q]
        for gi in range(n_groups):
            n0 = n
            j1 = starts[gi + 1] if gi + 1 <= n_groups else M
            for j in range(starts[gi], j1):
                n = _forbid(A[j], bx[j] * cq - by[j] * sq, C[j], lo, hi, n)
            if n_groups > 1:
                m = n - n0
                for i in range(m):
                    glo[i] = lo[n0 + i]
                    ghi[i] = hi[n0 + i]
                counts[gi, q] = _gaps(glo, ghi, m, g_lo[gi, q], g_hi[gi, q], kmax)
        counts[n_groups, q] = _gaps(lo, hi, n, g_lo[n_groups, q], g_hi[n_groups, q], kmax)
    if n_groups == 1:
        g_lo[0] = g_lo[1]
        g_hi[0] = g_hi[1]
        counts[0] = counts[1]
    return g_lo, g_hi, counts


# ------------------------------------------------------------------------------------------------
# Fast exact kernel: phase windows + block merge (no per-phase sort in the usual cases)
# ------------------------------------------------------------------------------------------------
@numba.njit(cache=True)
def _union(lo, hi, n, out_lo, out_hi):
    """Sorted disjoint components of the union of n bounded open intervals (touching ones merged).

    Exact. Grows one block from the widest interval by repeated passes that absorb every
    interval meeting the block (one pass in the common all-overlapping case); whatever is left
    after a few passes is merged with the block by argsort. ``lo``/``hi`` are scratch (reordered).
    """
    if n == 0:
        return 0
    best = 0
    wmax = -1.0
    for i in range(n):
        w = hi[i] - lo[i]
        if w > wmax:
            wmax = w
            best = i
    a = lo[best]
    b = hi[best]
    m = n - 1
    lo[best] = lo[m]
    hi[best] = hi[m]
    for _ in range(4):
        changed = False
        i = 0
        while i < m:
            if lo[i] <= b and hi[i] >= a:
                if lo[i] < a:
                    a = lo[i]
                if hi[i] > b:
                    b = hi[i]
                m -= 1
                lo[i] = lo[m]
                hi[i] = hi[m]
                changed = True
            else:
                i += 1
        if not changed or m == 0:
            break
    if m == 0:
        out_lo[0] = a
        out_hi[0] = b
        return 1
    lo[m] = a
    hi[m] = b
    m += 1
    order = np.argsort(lo[:m])
    c = 0
    cl = lo[order[0]]
    ch = hi[order[0]]
    for t in range(1, m):
        j = order[t]
        if lo[j] <= ch:
            if hi[j] > ch:
                ch = hi[j]
        else:
            out_lo[c] = cl
            out_hi[c] = ch
            c += 1
            cl = lo[j]
            ch = hi[j]
    out_lo[c] = cl
    out_hi[c] = ch
    return c + 1


@numba.njit(cache=True, inline="always")
def _emit_gaps(c_lo, c_hi, nc, low, up, g_lo, g_hi, kmax):
    """Allowed closed intervals: (0, ∞) minus (0, low) ∪ (up, ∞) ∪ the sorted components."""
    k = 0
    prev = low
    for i in range(nc):
        if c_hi[i] <= prev:
            continue
        if c_lo[i] > prev:
            nxt = min(c_lo[i], up)
            if nxt > prev:
                if k < kmax:
                    g_lo[k] = prev
                    g_hi[k] = nxt
                k += 1
        prev = c_hi[i]
        if prev >= up:
            break
    if up > prev:
        if k < kmax:
            g_lo[k] = prev
            g_hi[k] = up
        k += 1
    return k


@numba.njit(cache=True)
def bounds_kernel_fast(psi, A, C, bx, by, group, n_groups, win_beta3, win_idx3, win_alpha, alpha_max,
                       disc_geom, always_idx, order, kmax):
    """Allowed ℓ-intervals per phase for each group and combined (same result as :func:`bounds_kernel`).

    Constraints with A > 0 and C > 0 forbid an open disc of the λ = ℓe^{jψ} plane not containing
    the origin; a ray meets it only for |ψ − β| < α (β = arg of the disc centre, sin α = R/|centre|),
    so per phase only those inside the window are solved (found by binary search on β, sorted and
    tripled over ±2π). Every other constraint (``always_idx``) is solved at every phase; it only
    ever forbids (0, x), (x, ∞) or everything, which is a running max/min. Bounded intervals are
    merged per group by :func:`_union`, then the group components are merged for the combined bound.

    Parameters
    ----------
    psi : ndarray, shape (Q,)
        Nominal loop phases (rad), reduced to [0, 2π).
    A, C, bx, by : ndarray, shape (M,)
        Constraint coefficients (B(ψ) = bx cos ψ − by sin ψ).
    group : ndarray of int, shape (M,)
    n_groups : int
    win_beta3, win_idx3 : ndarray, shape (3W,)
        Window centres β (sorted, and shifted by −2π and +2π) and the constraint index of each.
    win_alpha : ndarray, shape (M,)
        Window half-widths (incl. a safety margin), by constraint index.
    alpha_max : float
    disc_geom : ndarray, shape (M, 5)
        Per windowed constraint: |centre|, cos β, sin β, R², C/A. The ray meets the disc at
        ℓ = |c| cos(ψ−β) ± √(R² − |c|² sin²(ψ−β)); the smaller root is (C/A)/larger (stable).
    always_idx : ndarray of int
        Constraints solved at every phase.
    order : ndarray of int, shape (Q,)
        Phase processing order (interleaved for load balance across threads).
    kmax : int

    Returns
    -------
    g_lo, g_hi : ndarray, shape (n_groups + 1, Q, kmax)
    counts : ndarray, shape (n_groups + 1, Q)
    """
    Q = psi.size
    M = A.size
    g_lo = np.full((n_groups + 1, Q, kmax), np.nan)
    g_hi = np.full((n_groups + 1, Q, kmax), np.nan)
    counts = np.zeros((n_groups + 1, Q), dtype=np.int64)
    gcount = np.zeros(n_groups + 1, dtype=np.int64)
    for j in range(M):
        gcount[group[j] + 1] += 2
    off = np.cumsum(gcount)
    blo = np.empty(2 * M + 1)
    bhi = np.empty(2 * M + 1)
    c_lo = np.empty(2 * M + 1)
    c_hi = np.empty(2 * M + 1)
    nb = np.zeros(n_groups, dtype=np.int64)
    low = np.zeros(n_groups)
    up = np.full(n_groups, _INF)
    tmp_lo = np.empty(2)
    tmp_hi = np.empty(2)
    for ii in range(Q):
        q = order[ii]
        p = psi[q]
        cq = np.cos(p)
        sq = np.sin(p)
        nb[:] = 0
        low[:] = 0.0
        up[:] = _INF
        j0 = np.searchsorted(win_beta3, p - alpha_max)
        j1 = np.searchsorted(win_beta3, p + alpha_max, side="right")
        n_always = always_idx.size
        for t in range(j1 - j0 + n_always):
            if t < j1 - j0:
                j = win_idx3[j0 + t]
                if abs(win_beta3[j0 + t] - p) > win_alpha[j]:
                    continue
                cm = disc_geom[j, 0]
                cosd = cq * disc_geom[j, 1] + sq * disc_geom[j, 2]
                sind = sq * disc_geom[j, 1] - cq * disc_geom[j, 2]
                d = disc_geom[j, 3] - cm * cm * sind * sind
                if d <= 0.0 or cosd <= 0.0:
                    continue
                rmax = cm * cosd + np.sqrt(d)
                rmin = disc_geom[j, 4] / rmax
                if rmax > rmin:
                    gj = group[j]
                    idx = off[gj] + nb[gj]
                    blo[idx] = rmin
                    bhi[idx] = rmax
                    nb[gj] += 1
                continue
            else:
                j = always_idx[t - (j1 - j0)]
            gj = group[j]
            k = _forbid(A[j], bx[j] * cq - by[j] * sq, C[j], tmp_lo, tmp_hi, 0)
            for r in range(k):
                lo_r = tmp_lo[r]
                hi_r = tmp_hi[r]
                if not hi_r > lo_r:
                    continue
                if lo_r <= 0.0:
                    if hi_r > low[gj]:
                        low[gj] = hi_r
                elif hi_r == _INF:
                    if lo_r < up[gj]:
                        up[gj] = lo_r
                else:
                    idx = off[gj] + nb[gj]
                    blo[idx] = lo_r
                    bhi[idx] = hi_r
                    nb[gj] += 1
        # per group: components, then gaps
        nc_tot = 0
        low_all = 0.0
        up_all = _INF
        for gi in range(n_groups):
            if low[gi] > low_all:
                low_all = low[gi]
            if up[gi] < up_all:
                up_all = up[gi]
            # keep only intervals reaching into (low, up)
            s = off[gi]
            m = 0
            for i in range(nb[gi]):
                if bhi[s + i] > low[gi] and blo[s + i] < up[gi]:
                    blo[s + m] = blo[s + i]
                    bhi[s + m] = bhi[s + i]
                    m += 1
            nc = _union(blo[s:s + m + 1], bhi[s:s + m + 1], m, c_lo[nc_tot:], c_hi[nc_tot:])
            if n_groups > 1:
                counts[gi, q] = _emit_gaps(c_lo[nc_tot:], c_hi[nc_tot:], nc, low[gi], up[gi],
                                           g_lo[gi, q], g_hi[gi, q], kmax)
            nc_tot += nc
        if n_groups > 1:
            nc = _union(c_lo, c_hi, nc_tot, blo, bhi)
            counts[n_groups, q] = _emit_gaps(blo, bhi, nc, low_all, up_all, g_lo[n_groups, q],
                                             g_hi[n_groups, q], kmax)
        else:
            counts[n_groups, q] = _emit_gaps(c_lo, c_hi, nc_tot, low_all, up_all, g_lo[n_groups, q],
                                             g_hi[n_groups, q], kmax)
    if n_groups == 1:
        g_lo[0] = g_lo[1]
        g_hi[0] = g_hi[1]
        counts[0] = counts[1]
    return g_lo, g_hi, counts
