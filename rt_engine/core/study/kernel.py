"""A whole run reduced on the fly to what its indices need: no signal rows kept.

``run_reduced`` is the batch simulator's compiled loop (``hybrid.run_steps``) with the same
``hybrid._advance`` per step -- so the trajectory is bit-identical to ``Stepper.run`` -- but each
row goes into one reused buffer and is folded into running maxima and sums of squares
(:data:`N_ACC` slots below); only the desired and measured piston displacement are kept (the
tracking delay's cross-correlation needs them). A non-finite row stops the run and records its step.

Maxima are exactly those of the full signals; sums of squares are summed in step order (numpy's
pairwise summation of the full signals may differ in the last bits: RMS values agree to ~1e-13).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from rt_engine.core.channels import CHANNEL_INDEX, N_CHANNELS
from rt_engine.core.hybrid import _FAST, Stepper, _advance

__all__ = ["run_reduced", "Reduced", "N_ACC"]

(A_PEAK, A_SQ, X1_PEAK, F_PEAK, FD_SQ, E_SQ, D_SQ, E_PEAK, D_PEAK, XP_PEAK, FD_PEAK, VP_PEAK, V_MAX,
 DRIFT, BAD, ROWS, N_ACC) = (0, 3, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20)
_C = {n: CHANNEL_INDEX[n] for n in ("a1", "a2", "a3", "x1", "x2", "x3", "F", "f_d", "xp_des", "xp", "vp",
                                     "v_cmd")}
C_A1, C_A2, C_A3 = _C["a1"], _C["a2"], _C["a3"]
C_X1, C_X2, C_X3, C_F, C_FD = _C["x1"], _C["x2"], _C["x3"], _C["F"], _C["f_d"]
C_XPD, C_XP, C_VP, C_VC = _C["xp_des"], _C["xp"], _C["vp"], _C["v_cmd"]


@njit(inline="always", **_FAST)
def _fold(row, k, acc, xpd, xpm):
    """Fold sample row ``k`` into ``acc``; False (and ``acc[BAD] = k``) if it is not finite."""
    s = 0.0
    for i in range(row.shape[0]):
        s += row[i]
    if not math.isfinite(s):
        acc[BAD] = k
        return False
    for i in range(3):
        a = row[C_A1 + i]
        acc[A_PEAK + i] = max(acc[A_PEAK + i], abs(a))
        acc[A_SQ + i] += a * a
    x1 = row[C_X1]
    acc[X1_PEAK] = max(acc[X1_PEAK], abs(x1))
    acc[F_PEAK] = max(acc[F_PEAK], abs(row[C_F]))
    fd = row[C_FD]
    acc[FD_SQ] += fd * fd
    acc[FD_PEAK] = max(acc[FD_PEAK], abs(fd))
    d = row[C_XPD]
    m = row[C_XP]
    e = m - d
    acc[E_SQ] += e * e
    acc[D_SQ] += d * d
    acc[E_PEAK] = max(acc[E_PEAK], abs(e))
    acc[D_PEAK] = max(acc[D_PEAK], abs(d))
    acc[XP_PEAK] = max(acc[XP_PEAK], abs(m))
    acc[VP_PEAK] = max(acc[VP_PEAK], abs(row[C_VP]))
    acc[V_MAX] = max(acc[V_MAX], row[C_VC])
    x2 = row[C_X2]
    acc[DRIFT] = max(acc[DRIFT], abs(x1 - 0.0), abs(x2 - x1), abs(row[C_X3] - x2))
    acc[ROWS] += 1.0
    xpd[k] = d
    xpm[k] = m
    return True


@njit(nogil=True, **_FAST)
def _run_fold(S, K, n, ag, Q, IP, bw, row, W, acc, xpd, xpm):
    k = K[0]
    for i in range(n):
        _advance(S, k + i, ag, Q, IP, bw, row, W)
        if not _fold(row, k + i + 1, acc, xpd, xpm):
            K[0] = k + i + 1
            return
    K[0] = k + n


class Reduced:
    """What :func:`run_reduced` returns: the accumulators and the two piston signals.

    ``acc`` slots: A_PEAK (3) max |a_i|, A_SQ (3) sum a_i^2, X1_PEAK, F_PEAK, FD_SQ, E_SQ
    (xp - xp_des), D_SQ (xp_des), E_PEAK, D_PEAK, XP_PEAK, FD_PEAK, VP_PEAK, V_MAX (max v_cmd),
    DRIFT, BAD (first non-finite row, -1 if none), ROWS (rows folded).
    """

    def __init__(self, acc: np.ndarray, xpd: np.ndarray, xpm: np.ndarray, dt: float):
        self.acc, self.xpd, self.xpm, self.dt = acc, xpd, xpm, dt

    @property
    def bad_step(self) -> int | None:
        """The first row with a NaN/inf, or None."""
        return None if self.acc[BAD] < 0 else int(self.acc[BAD])

    @property
    def rows(self) -> int:
        return int(self.acc[ROWS])

    def rms(self, slot: int) -> float:
        return math.sqrt(self.acc[slot] / self.acc[ROWS])


def run_reduced(params, ag: np.ndarray, xpd: np.ndarray | None = None,
                xpm: np.ndarray | None = None) -> Reduced:
    """One whole run of ``params`` on ``ag`` (m/s^2 at the loop step), reduced (module docstring).

    Parameters
    ----------
    params : SimulationParams
    ag : ndarray
        ``n_steps + 1`` samples.
    xpd, xpm : ndarray, optional
        Buffers of at least ``len(ag)`` floats for the piston signals (reused across runs).

    Returns
    -------
    Reduced
    """
    st = Stepper(params, ag)
    n = st.n_steps + 1
    xpd = np.empty(n) if xpd is None or xpd.shape[0] < n else xpd
    xpm = np.empty(n) if xpm is None or xpm.shape[0] < n else xpm
    acc = np.zeros(N_ACC)
    acc[V_MAX] = -math.inf
    acc[BAD] = -1.0
    m = st._m
    row = np.empty(N_CHANNELS)
    if _fold(st.initial_row, 0, acc, xpd, xpm):
        _run_fold(st.S, st.K, st.n_steps, st.ag, m.Q, m.IP, m.bw, row, st._work, acc, xpd, xpm)
    return Reduced(acc, xpd[:n], xpm[:n], params.dt)
