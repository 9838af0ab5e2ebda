"""Compiled (numba) kernel for the closed-form bounds: one fused pass over phases × constraints.

Every spec inequality at one frequency has the form ``A ℓ² + B(ψ) ℓ + C ≥ 0`` with A, C
independent of the phase and ``B(ψ) = bx·cos ψ − by·sin ψ`` (a rotated cosine). The kernel
solves each one in closed form (stable quadratic roots), collects the forbidden open intervals
and computes the gaps of their union per group (spec) and over all groups.
Same mathematics as :mod:`rt_engine.core.qft.bounds` (the numpy reference), only fused.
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
_SLOTS = 8


@numba.njit(cache=True)
def _premerge(lo, hi, n):
    """Merge overlapping intervals into a few runs in one pass (exact: only overlapping or touching
    intervals are joined); returns the new count, the runs first in ``lo``/``hi``.

    The intervals of neighbouring template points arrive close together but interleaved between
    a few clusters (the top and the bottom of a large template), so up to ``_SLOTS`` runs are kept
    open; an interval meeting none of them opens a run, evicting the oldest to the output."""
    rl = np.empty(_SLOTS)
    rh = np.empty(_SLOTS)
    nr = 0
    out = 0
    nxt = 0                     # the slot evicted next (round robin)
    for i in range(n):
        a = lo[i]
        b = hi[i]
        hit = -1
        for k in range(nr):
            if a <= rh[k] and b >= rl[k]:
                hit = k
                break
        if hit >= 0:
            if a < rl[hit]:
                rl[hit] = a
            if b > rh[hit]:
                rh[hit] = b
            continue
        if nr < _SLOTS:
            rl[nr] = a
            rh[nr] = b
            nr += 1
            continue
        lo[out] = rl[nxt]       # out <= i: only already-read entries are overwritten
        hi[out] = rh[nxt]
        out += 1
        rl[nxt] = a
        rh[nxt] = b
        nxt = (nxt + 1) % _SLOTS
    for k in range(nr):
        lo[out] = rl[k]
        hi[out] = rh[k]
        out += 1
    return out


@numba.njit(cache=True)
def _union(lo, hi, n, out_lo, out_hi):
    """Sorted disjoint components of the union of n bounded open intervals (touching ones merged).

    Exact. Grows one block from the widest interval by repeated passes that absorb every
    interval meeting the block (one pass in the common all-overlapping case); whatever is left
    after a few passes is merged with the block by argsort. ``lo``/``hi`` are scratch (reordered).
    """
    if n == 0:
        return 0
    if n > 16:
        n = _premerge(lo, hi, n)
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


@numba.njit(cache=True, parallel=True)
def bounds_kernel_fast(psi, A, C, bx, by, group, n_groups, wb, wa, wgeom, wgrp, alpha_max,
                       always_idx, kmax, low_idx, low_u, low_start, n_runs=1):
    """Allowed ℓ-intervals per phase for each group and combined (same result as :func:`bounds_kernel`).

    Constraints with A > 0 and C > 0 forbid an open disc of the λ = ℓe^{jψ} plane not containing
    the origin; a ray meets it only for |ψ − β| < α (β = arg of the disc centre, sin α = R/|centre|),
    so per phase only those inside the window are solved (found by binary search on β, sorted and
    tripled over ±2π; their geometry is stored in that order, read sequentially). Constraints with
    A > 0 > C (a disc containing the origin) forbid (0, x(ψ)): only the largest x per group
    matters, found by walking them by a descending bound until it falls below the maximum
    found. Every other constraint (``always_idx``) is solved at every phase; it forbids
    (0, x), (x, ∞), everything or a bounded interval. The bounded intervals of a group that
    reach into its (low, up) are merged on the fly into a few open runs (:func:`_premerge`'s
    rule), then its components found by :func:`_union`; the groups' components are merged for
    the combined bound. All exact: only overlapping intervals are ever joined.

    The phases are independent, so they are cut into one contiguous run per thread
    (:func:`_fast_phases`, each with its own scratch): the same arithmetic per phase whatever the
    cut, so the same intervals (the previous phase's maximiser, tried first, only saves work).
    Why: the vibration presets' exact templates (4 frequencies × 361 phases, 3 specs) took 9–16 ms
    on one core of this 2-core box, against a 10 ms target.

    Parameters
    ----------
    psi : ndarray, shape (Q,)
        Nominal loop phases (rad), reduced to [0, 2π).
    A, C, bx, by : ndarray, shape (M,)
        Constraint coefficients (B(ψ) = bx cos ψ − by sin ψ).
    group : ndarray of int, shape (M,)
    n_groups : int
    wb, wa : ndarray, shape (3W,)
        Window centres β (sorted, and shifted by −2π and +2π) and half-widths (incl. a margin).
    wgeom : ndarray, shape (3W, 5)
        Per windowed entry: |centre|, cos β, sin β, R², C/A. The ray meets the disc at
        ℓ = |c| cos(ψ−β) ± √(R² − |c|² sin²(ψ−β)); the smaller root is (C/A)/larger (stable).
    wgrp : ndarray of int, shape (3W,)
        Group of each windowed entry.
    alpha_max : float
    always_idx : ndarray of int
        Constraints solved at every phase.
    kmax : int
    low_idx, low_u : ndarray
        The A > 0 > C constraints, by group and by descending ``low_u`` ≥ max over ψ of x; the
        previous phase's maximiser is tried first.
    low_start : ndarray of int, shape (n_groups + 1,)
        Start of each group's run in ``low_idx``.
    n_runs : int
        Runs of phases computed in parallel (e.g. ``numba.get_num_threads()``).

    Returns
    -------
    g_lo, g_hi : ndarray, shape (n_groups + 1, Q, kmax)
    counts : ndarray, shape (n_groups + 1, Q)
    """
    Q = psi.size
    g_lo = np.full((n_groups + 1, Q, kmax), np.nan)
    g_hi = np.full((n_groups + 1, Q, kmax), np.nan)
    counts = np.zeros((n_groups + 1, Q), dtype=np.int64)
    n_runs = max(1, min(Q, n_runs))
    for c in numba.prange(n_runs):
        _fast_phases(c * Q // n_runs, (c + 1) * Q // n_runs, psi, A, C, bx, by, group, n_groups, wb, wa,
                     wgeom, wgrp, alpha_max, always_idx, kmax, low_idx, low_u, low_start, g_lo, g_hi, counts)
    if n_groups == 1:
        g_lo[0] = g_lo[1]
        g_hi[0] = g_hi[1]
        counts[0] = counts[1]
    return g_lo, g_hi, counts


@numba.njit(cache=True)
def _fast_phases(q0, q1, psi, A, C, bx, by, group, n_groups, wb, wa, wgeom, wgrp, alpha_max,
                 always_idx, kmax, low_idx, low_u, low_start, g_lo, g_hi, counts):
    """Phases ``q0 .. q1 - 1`` of :func:`bounds_kernel_fast`, into its output arrays."""
    M = A.size
    S = _SLOTS
    gcount = np.zeros(n_groups + 1, dtype=np.int64)
    for j in range(M):
        gcount[group[j] + 1] += 2
    off = np.cumsum(gcount)
    blo = np.empty(2 * M + S * n_groups + 1)
    bhi = np.empty(2 * M + S * n_groups + 1)
    c_lo = np.empty(2 * M + S * n_groups + 1)
    c_hi = np.empty(2 * M + S * n_groups + 1)
    for gi in range(n_groups):                      # room for each group's runs after its intervals
        off[gi] += S * gi
    nb = np.zeros(n_groups, dtype=np.int64)
    low = np.zeros(n_groups)
    up = np.full(n_groups, _INF)
    rl = np.empty((n_groups, S))
    rh = np.empty((n_groups, S))
    nr = np.zeros(n_groups, dtype=np.int64)
    nxt = np.zeros(n_groups, dtype=np.int64)
    tmp_lo = np.empty(2)
    tmp_hi = np.empty(2)
    prev_best = low_start[:n_groups].copy()
    n_always = always_idx.size
    for q in range(q0, q1):
        p = psi[q]
        cq = np.cos(p)
        sq = np.sin(p)
        nb[:] = 0
        nr[:] = 0
        nxt[:] = 0
        low[:] = 0.0
        up[:] = _INF
        for t in range(n_always):
            j = always_idx[t]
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
        # the origin-containing discs: running maximum of x, walked by descending bound
        for gi in range(n_groups):
            k0 = low_start[gi]
            k1 = low_start[gi + 1]
            if k1 == k0:
                continue
            kb = prev_best[gi]
            j = low_idx[kb]
            if _forbid(A[j], bx[j] * cq - by[j] * sq, C[j], tmp_lo, tmp_hi, 0) == 1 and tmp_hi[0] > low[gi]:
                low[gi] = tmp_hi[0]
            for kk in range(k0, k1):
                if low_u[kk] <= low[gi]:
                    break
                j = low_idx[kk]
                if _forbid(A[j], bx[j] * cq - by[j] * sq, C[j], tmp_lo, tmp_hi, 0) == 1 \
                        and tmp_hi[0] > low[gi]:
                    low[gi] = tmp_hi[0]
                    kb = kk
            prev_best[gi] = kb
        # the windowed discs, merged on the fly into open runs per group
        j0 = np.searchsorted(wb, p - alpha_max)
        j1 = np.searchsorted(wb, p + alpha_max, side="right")
        for j in range(j0, j1):
            if abs(wb[j] - p) > wa[j]:
                continue
            cm = wgeom[j, 0]
            cosd = cq * wgeom[j, 1] + sq * wgeom[j, 2]
            if cosd <= 0.0:
                continue
            sind = sq * wgeom[j, 1] - cq * wgeom[j, 2]
            d = wgeom[j, 3] - cm * cm * sind * sind
            if d <= 0.0:
                continue
            rmax = cm * cosd + np.sqrt(d)
            rmin = wgeom[j, 4] / rmax
            gj = wgrp[j]
            if not rmax > rmin or rmax <= low[gj] or rmin >= up[gj]:
                continue
            hit = -1
            for k in range(nr[gj]):
                if rmin <= rh[gj, k] and rmax >= rl[gj, k]:
                    hit = k
                    break
            if hit >= 0:
                if rmin < rl[gj, hit]:
                    rl[gj, hit] = rmin
                if rmax > rh[gj, hit]:
                    rh[gj, hit] = rmax
            elif nr[gj] < S:
                rl[gj, nr[gj]] = rmin
                rh[gj, nr[gj]] = rmax
                nr[gj] += 1
            else:                                   # evict the oldest run to the group's list
                k = nxt[gj]
                idx = off[gj] + nb[gj]
                blo[idx] = rl[gj, k]
                bhi[idx] = rh[gj, k]
                nb[gj] += 1
                rl[gj, k] = rmin
                rh[gj, k] = rmax
                nxt[gj] = (k + 1) % S
        # per group: components, then gaps
        nc_tot = 0
        low_all = 0.0
        up_all = _INF
        for gi in range(n_groups):
            if low[gi] > low_all:
                low_all = low[gi]
            if up[gi] < up_all:
                up_all = up[gi]
            s0 = off[gi]
            for k in range(nr[gi]):
                blo[s0 + nb[gi]] = rl[gi, k]
                bhi[s0 + nb[gi]] = rh[gi, k]
                nb[gi] += 1
            # keep only intervals reaching into (low, up)
            m = 0
            for i in range(nb[gi]):
                if bhi[s0 + i] > low[gi] and blo[s0 + i] < up[gi]:
                    blo[s0 + m] = blo[s0 + i]
                    bhi[s0 + m] = bhi[s0 + i]
                    m += 1
            nc = _union(blo[s0:s0 + m + 1], bhi[s0:s0 + m + 1], m, c_lo[nc_tot:], c_hi[nc_tot:])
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


@numba.njit(cache=True)
def subtract_kernel(a_lo, a_hi, c_lo, c_hi):
    """Per row: closed allowed intervals (a_lo, a_hi) minus open intervals (c_lo, c_hi), NaN-padded.

    Returns
    -------
    o_lo, o_hi : ndarray, shape (Q, K + J)
    """
    Q, K = a_lo.shape
    J = c_lo.shape[1]
    o_lo = np.full((Q, K + J), np.nan)
    o_hi = np.full((Q, K + J), np.nan)
    cl = np.empty(J)
    ch = np.empty(J)
    for q in range(Q):
        nc = 0
        for j in range(J):
            if c_lo[q, j] == c_lo[q, j] and c_hi[q, j] > c_lo[q, j]:
                cl[nc] = c_lo[q, j]
                ch[nc] = c_hi[q, j]
                nc += 1
        order = np.argsort(cl[:nc])
        n = 0
        for k in range(K):
            lo = a_lo[q, k]
            hi = a_hi[q, k]
            if lo != lo:
                continue
            for jj in range(nc):
                j = order[jj]
                if ch[j] <= lo or cl[j] >= hi:
                    continue
                if cl[j] > lo:                  # the piece below this cut survives
                    o_lo[q, n] = lo
                    o_hi[q, n] = cl[j]
                    n += 1
                lo = max(lo, ch[j])
                if lo >= hi:
                    break
            if lo <= hi and not (lo == hi and hi == _INF):
                o_lo[q, n] = lo
                o_hi[q, n] = hi
                n += 1
    return o_lo, o_hi
