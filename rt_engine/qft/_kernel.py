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
