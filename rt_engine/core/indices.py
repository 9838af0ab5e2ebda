"""Performance indices J1-J6 of the paper's Table 1 and the tracking indices of hybrid testing.

All indices are computed from sample rows in the order of :mod:`rt_engine.core.channels`. RMS values
are averages over every sample of the run (``sqrt(mean(x**2))``, the initial row included), the
discrete form of ``(1/tau * integral_0^tau x^2 dt)^(1/2)`` over the whole record.

J1/J2 are relative to the *uncontrolled* building (no damper) under the same record and scale:
pass its signals (or the dict :func:`reference_values` makes of them) as the reference.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from rt_engine.core.channels import CHANNEL_INDEX, N_CHANNELS

__all__ = [
    "G", "FLOOR_MASS_KG", "BUILDING_WEIGHT_N", "compute_indices", "reference_values",
    "tracking_indices", "time_delay", "INDEX_KEYS",
]

G = 9.80665
FLOOR_MASS_KG = 20253.0                   # MODEL.md: M = diag(20253, 20253, 20253) kg
BUILDING_WEIGHT_N = 3 * FLOOR_MASS_KG * G   # W = 3 m g, the J5 normalisation

_ACC = [CHANNEL_INDEX[c] for c in ("a1", "a2", "a3")]
_X1, _A1 = CHANNEL_INDEX["x1"], CHANNEL_INDEX["a1"]
_F, _FD = CHANNEL_INDEX["F"], CHANNEL_INDEX["f_d"]
_T, _XP_DES, _XP = CHANNEL_INDEX["t"], CHANNEL_INDEX["xp_des"], CHANNEL_INDEX["xp"]

INDEX_KEYS = ("J1", "J2", "J3", "J4", "J5", "J6", "tracking_delay_ms", "tracking_rms_pct",
              "tracking_peak_pct", "uncontrolled_peak_acc", "uncontrolled_rms_acc")


def _rows(signals, what: str) -> np.ndarray:
    s = np.asarray(signals, dtype=float)
    if s.ndim != 2 or s.shape[1] != N_CHANNELS or s.shape[0] < 2:
        raise ValueError(f"{what}: expected an (n>=2, {N_CHANNELS}) array of sample rows, "
                         f"got shape {s.shape}")
    return s


def _rms(x: np.ndarray, axis=0) -> np.ndarray:
    return np.sqrt(np.mean(np.square(x), axis=axis))


def reference_values(signals) -> dict:
    """The uncontrolled values J1/J2 are normalised by.

    Parameters
    ----------
    signals : array_like, shape (n, N_CHANNELS)
        Sample rows of the uncontrolled run.

    Returns
    -------
    dict
        ``uncontrolled_peak_acc``: max over floors and time of |absolute acceleration| [m/s^2];
        ``uncontrolled_rms_acc``: max over floors of the RMS absolute acceleration [m/s^2].
    """
    s = _rows(signals, "reference_signals")
    acc = s[:, _ACC]
    return {"uncontrolled_peak_acc": float(np.max(np.abs(acc))),
            "uncontrolled_rms_acc": float(np.max(_rms(acc)))}


@njit(cache=True, error_model="numpy")
def _dot(a, b):
    """sum_k a[k] * b[k] in 8 interleaved partial sums: 8 independent add chains instead of one
    (~3x a plain loop; no BLAS thread pool to wake)."""
    n = a.shape[0]
    s0 = s1 = s2 = s3 = s4 = s5 = s6 = s7 = 0.0
    for k in range(n // 8):
        i = 8 * k
        s0 += a[i] * b[i]
        s1 += a[i + 1] * b[i + 1]
        s2 += a[i + 2] * b[i + 2]
        s3 += a[i + 3] * b[i + 3]
        s4 += a[i + 4] * b[i + 4]
        s5 += a[i + 5] * b[i + 5]
        s6 += a[i + 6] * b[i + 6]
        s7 += a[i + 7] * b[i + 7]
    t = 0.0
    for k in range(n // 8 * 8, n):
        t += a[k] * b[k]
    return ((s0 + s1) + (s2 + s3)) + ((s4 + s5) + (s6 + s7)) + t


@njit(cache=True, error_model="numpy")
def _coefficients(d, m, ed, em, lo, hi, tiny):
    """Correlation coefficients of ``d[k]`` and ``m[k + lag]`` over their overlap, for
    ``lag = lo .. hi`` (means removed beforehand; ``ed``, ``em`` the whole signals' energies)."""
    n = d.shape[0]
    out = np.empty(hi - lo + 1)
    for i in range(hi - lo + 1):
        lag = lo + i
        p = max(lag, 0)
        q = max(-lag, 0)
        a = d[q:n - p]                      # d[k], k = q .. n-1-p
        b = m[p:n - q]                      # m[k + lag], the same k
        e_d = ed - _dot(d[:q], d[:q]) - _dot(d[n - p:], d[n - p:])
        e_m = em - _dot(m[:p], m[:p]) - _dot(m[n - q:], m[n - q:])
        out[i] = _dot(a, b) / math.sqrt(max(e_d * e_m, tiny))
    return out


@njit(cache=True, error_model="numpy")
def _box(x, q):
    """Sums of ``x`` over consecutive blocks of ``q`` samples (a trailing partial block dropped)."""
    nb = x.shape[0] // q
    out = np.empty(nb)
    for b in range(nb):
        t = 0.0
        for j in range(q):
            t += x[q * b + j]
        out[b] = t
    return out


_TINY = float(np.finfo(float).tiny)
_COARSE = 8          # the coarse search's step in lags (and its box average's length)


def time_delay(desired, measured, dt: float, max_lag_s: float = 0.1) -> float | None:
    """Delay of ``measured`` behind ``desired`` by cross-correlation [s].

    The lag maximising the correlation coefficient of ``desired[k]`` and ``measured[k + lag]``
    over their overlap (means removed) within ``|lag| <= max_lag_s`` is refined to sub-sample
    resolution by fitting a parabola through the peak and its two neighbours.
    Positive: ``measured`` lags ``desired``.

    Parameters
    ----------
    desired, measured : array_like
        Equal-length signals at step ``dt``.
    dt : float
        Sample step [s].
    max_lag_s : float
        Largest delay searched [s].

    Returns
    -------
    float or None
        The delay [s]; None when either signal is constant (no correlation peak).

    Notes
    -----
    Computed without a whole-signal cross-correlation (which cost three FFTs of the record's
    length for the few hundred lags wanted): a coarse search on the signals box-averaged over 8
    samples, at every 8th lag, finds the peak's neighbourhood (the averaging smooths the
    correlation over +-8 lags, so even a one-sample-wide peak shows at its nearest coarse lag);
    then the exact coefficient -- one dot product per lag -- at every lag within 8 of it, the
    window widened while its maximum sits on its edge. Against the previous FFT computation of the
    same definition the delays agree to ~1e-10 relative (FFT rounding against direct sums, both
    ~1e-16 on the coefficients, amplified by the parabola's small curvature); measured on every
    controller and record in ``tests/core/test_indices.py`` and ``tests/core/test_kernel_golden.py``.
    """
    d = np.asarray(desired, dtype=float)
    m = np.asarray(measured, dtype=float)
    if d.shape != m.shape or d.ndim != 1:
        raise ValueError(f"desired and measured must be 1-D of equal length, got {d.shape} and {m.shape}")
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be finite and > 0, got {dt!r}")
    d = d - d.mean()
    m = m - m.mean()
    if not (np.any(d) and np.any(m)) or not (np.all(np.isfinite(d)) and np.all(np.isfinite(m))):
        return None
    n = d.size
    max_lag = max(1, min(n - 2, int(round(max_lag_s / dt))))
    ed, em = _dot(d, d), _dot(m, m)
    q = _COARSE
    nb = n // q
    if max_lag <= 2 * q or nb < 4 * (max_lag // q + 1):
        lo, hi = -max_lag, max_lag                      # short window or signal: every lag
    else:
        ds, ms = _box(d, q), _box(m, q)
        J = max_lag // q
        coarse = _coefficients(ds, ms, _dot(ds, ds), _dot(ms, ms), -J, J, _TINY)
        c = q * (int(np.argmax(coarse)) - J)
        lo, hi = max(-max_lag, c - q), min(max_lag, c + q)
    vals = _coefficients(d, m, ed, em, lo, hi, _TINY)
    while True:                                     # widen while the maximum is on an open edge
        i = int(np.argmax(vals))
        if i == 0 and lo > -max_lag:
            new = max(-max_lag, lo - q)
            vals, lo = np.concatenate([_coefficients(d, m, ed, em, new, lo - 1, _TINY), vals]), new
        elif i == vals.size - 1 and hi < max_lag:
            new = min(max_lag, hi + q)
            vals, hi = np.concatenate([vals, _coefficients(d, m, ed, em, hi + 1, new, _TINY)]), new
        else:
            break
    frac = 0.0
    if 0 < i < len(vals) - 1:
        y0, y1, y2 = vals[i - 1], vals[i], vals[i + 1]
        denom = y0 - 2.0 * y1 + y2
        if denom < 0.0:
            frac = 0.5 * (y0 - y2) / denom
    return float((lo + i + frac) * dt)


def tracking_indices(xp_des, xp, dt: float, max_lag_s: float = 0.1) -> dict:
    """Tracking quality between desired and measured piston displacement.

    Normalisations (as in the RTHS benchmark of Silva et al. 2020):

    - ``tracking_delay_ms``: :func:`time_delay` of ``xp`` behind ``xp_des`` [ms];
    - ``tracking_rms_pct``: ``100 * sqrt(sum (xp - xp_des)^2 / sum xp_des^2)`` — the RMS error
      divided by the RMS of the desired displacement [%];
    - ``tracking_peak_pct``: ``100 * max|xp - xp_des| / max|xp_des|`` [%].

    Parameters
    ----------
    xp_des, xp : array_like
        Desired and measured piston displacement [m] at step ``dt``.
    dt : float
        Sample step [s].
    max_lag_s : float
        Largest delay searched [s].

    Returns
    -------
    dict
        The three values; each None when undefined (desired displacement identically zero,
        a constant signal, or non-finite samples).
    """
    d = np.asarray(xp_des, dtype=float)
    m = np.asarray(xp, dtype=float)
    none = {"tracking_delay_ms": None, "tracking_rms_pct": None, "tracking_peak_pct": None}
    if d.shape != m.shape:
        raise ValueError(f"xp_des and xp must have equal shapes, got {d.shape} and {m.shape}")
    if not (np.all(np.isfinite(d)) and np.all(np.isfinite(m))) or not np.any(d):
        return none
    e = m - d
    delay = time_delay(d, m, dt, max_lag_s)
    return {
        "tracking_delay_ms": None if delay is None else delay * 1e3,
        "tracking_rms_pct": float(100.0 * math.sqrt(np.sum(e * e) / np.sum(d * d))),
        "tracking_peak_pct": float(100.0 * np.max(np.abs(e)) / np.max(np.abs(d))),
    }


def _controller_of(params) -> str | None:
    if params is None:
        return None
    if isinstance(params, dict):
        return params.get("controller")
    return getattr(params, "controller", None)


def _weight_of(params) -> float:
    """Building weight W = 3 m g: ``params.building().weight`` when available, else MODEL.md's."""
    building = getattr(params, "building", None)
    if callable(building):
        building = building()
    w = getattr(building, "weight", None)
    if isinstance(w, int | float) and math.isfinite(w) and w > 0:
        return float(w)
    return BUILDING_WEIGHT_N


def compute_indices(signals, reference_signals=None, params=None, *, weight_n: float | None = None,
                    max_lag_s: float = 0.1) -> dict:
    """J1-J6 (paper Table 1, MODEL.md "Indices") and the tracking indices of one run.

    - ``J1`` = max_{i,t} |a_i(t)| / max_{i,t} |a_i^unc(t)|: peak absolute floor acceleration
      over the three floors, relative to the uncontrolled building's [-];
    - ``J2`` = max_i RMS(a_i) / max_i RMS(a_i^unc): the same for the RMS floor acceleration [-];
    - ``J3`` = max_t |x1(t)| * 100: first-floor peak drift [cm];
    - ``J4`` = max_t |a_1(t)|: first-floor peak absolute acceleration [m/s^2];
    - ``J5`` = max_t |F(t)| / W, F = S_F f_d the force on the structure, W = 3 m g [-];
    - ``J6`` = RMS(f_d): damper force at damper scale [N] (Table 2's unit);
    - tracking indices of :func:`tracking_indices` (xp_des vs xp);
    - ``uncontrolled_peak_acc`` / ``uncontrolled_rms_acc`` [m/s^2]: the reference used.

    For the uncontrolled run itself (``params.controller == "uncontrolled"``) J5 = J6 = 0, the
    tracking indices are None (no damper, no actuator), and the run is its own reference
    (J1 = J2 = 1) if none is given.

    Parameters
    ----------
    signals : array_like, shape (n, N_CHANNELS)
        Sample rows of the run.
    reference_signals : array_like or dict, optional
        The uncontrolled run's sample rows, or the dict of :func:`reference_values`. Without it
        J1, J2 and the reference values are None (except for an uncontrolled run).
    params : SimulationParams or dict, optional
        Used for the controller name and, if it carries them, the building mass or weight.
    weight_n : float, optional
        Building weight W [N] overriding the one from ``params`` (default 3 * 20253 kg * g).
    max_lag_s : float
        Largest tracking delay searched [s].

    Returns
    -------
    dict
        Plain floats or None, keys ``INDEX_KEYS``.
    """
    s = _rows(signals, "signals")
    uncontrolled = _controller_of(params) == "uncontrolled"
    if reference_signals is None:
        ref = reference_values(s) if uncontrolled else None
    elif isinstance(reference_signals, dict):
        ref = {k: float(reference_signals[k]) for k in ("uncontrolled_peak_acc", "uncontrolled_rms_acc")}
    else:
        ref = reference_values(reference_signals)
    W = float(weight_n) if weight_n is not None else _weight_of(params)
    if not (math.isfinite(W) and W > 0):
        raise ValueError(f"weight_n must be finite and > 0, got {weight_n!r}")

    acc = s[:, _ACC]
    peak, rms = float(np.max(np.abs(acc))), float(np.max(_rms(acc)))
    out: dict = {
        "J1": None, "J2": None,
        "J3": float(np.max(np.abs(s[:, _X1])) * 100.0),
        "J4": float(np.max(np.abs(s[:, _A1]))),
        "J5": 0.0 if uncontrolled else float(np.max(np.abs(s[:, _F])) / W),
        "J6": 0.0 if uncontrolled else float(_rms(s[:, _FD])),
    }
    if ref is not None:
        out["J1"] = peak / ref["uncontrolled_peak_acc"] if ref["uncontrolled_peak_acc"] > 0 else None
        out["J2"] = rms / ref["uncontrolled_rms_acc"] if ref["uncontrolled_rms_acc"] > 0 else None
    if uncontrolled:
        out.update({"tracking_delay_ms": None, "tracking_rms_pct": None, "tracking_peak_pct": None})
    else:
        dt = float(s[1, _T] - s[0, _T])
        out.update(tracking_indices(s[:, _XP_DES], s[:, _XP], dt if dt > 0 else 1.0, max_lag_s))
    out["uncontrolled_peak_acc"] = None if ref is None else ref["uncontrolled_peak_acc"]
    out["uncontrolled_rms_acc"] = None if ref is None else ref["uncontrolled_rms_acc"]
    return out
