"""Performance indices J1-J6 of the paper's Table 1 and the tracking indices of hybrid testing.

All indices are computed from sample rows in the order of :mod:`rt_engine.channels`. RMS values
are averages over every sample of the run (``sqrt(mean(x**2))``, the initial row included), the
discrete form of ``(1/tau * integral_0^tau x^2 dt)^(1/2)`` over the whole record.

J1/J2 are relative to the *uncontrolled* building (no damper) under the same record and scale:
pass its signals (or the dict :func:`reference_values` makes of them) as the reference.
"""

from __future__ import annotations

import math

import numpy as np

from rt_engine.channels import CHANNEL_INDEX, N_CHANNELS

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
    nfft = 1 << int(math.ceil(math.log2(2 * n)))
    cc = np.fft.irfft(np.conj(np.fft.rfft(d, nfft)) * np.fft.rfft(m, nfft), nfft)
    # cc[lag] for lag >= 0, cc[nfft + lag] for lag < 0
    lags = np.arange(-max_lag, max_lag + 1)
    # normalised per lag by the energies of the overlapping parts (a correlation coefficient):
    # an exact shift gives exactly 1 at its lag, and no pull of the peak towards lag 0
    cd = np.concatenate([[0.0], np.cumsum(d * d)])
    cm = np.concatenate([[0.0], np.cumsum(m * m)])
    pos = np.clip(lags, 0, None)
    neg = np.clip(-lags, 0, None)
    e_d = cd[n - pos] - cd[neg]           # d[k], k = neg .. n-1-pos
    e_m = cm[n - neg] - cm[pos]           # m[k+lag], same k
    raw = np.concatenate([cc[nfft - max_lag:], cc[: max_lag + 1]])
    window = raw / np.sqrt(np.maximum(e_d * e_m, np.finfo(float).tiny))
    i = int(np.argmax(window))
    frac = 0.0
    if 0 < i < window.size - 1:
        y0, y1, y2 = window[i - 1], window[i], window[i + 1]
        denom = y0 - 2.0 * y1 + y2
        if denom < 0.0:
            frac = 0.5 * (y0 - y2) / denom
    return float((lags[i] + frac) * dt)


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
