"""Safety: rig limits as data, the per-step trip monitor, e-stop, and the pre-run envelope check.

A trip (limit exceeded, measurement timeout, NaN/inf, e-stop) ends a run ``aborted`` with the
reason and the step; the engine then commands voltage 0 and actuator hold. Voltage is never a
trip during a run: the command is clamped to ``[voltage_min, voltage_max]``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields, replace

import numpy as np

from rt_engine.core.channels import CHANNEL_INDEX
from rt_engine.core.errors import FieldError

__all__ = ["Limits", "LimitsError", "LimitKey", "LIMIT_KEYS", "PEAK_KEYS", "tightest_limits", "Trip",
           "SafetyMonitor", "EnvelopeError", "envelope_peaks", "envelope_violations", "peak_violations"]

_IX = {n: CHANNEL_INDEX[n] for n in ("x1", "x2", "x3", "xp", "vp", "f_d", "v_cmd")}


class LimitsError(FieldError):
    """An invalid limit or an override beyond the rig's hard limit (``loc``: ``("limits", key)``)."""


class EnvelopeError(ValueError):
    """A run refused by the pre-run envelope check; ``violations`` lists each reason."""

    def __init__(self, violations: list[str]):
        super().__init__("pre-run envelope check refused the run: " + "; ".join(violations))
        self.violations = violations


@dataclass(frozen=True)
class Limits:
    """Limits of one rig (SI units). Defaults: the RD-1005 MR damper on its actuator.

    Attributes
    ----------
    stroke_m : piston stroke half-range (RD-1005: 25.4 mm stroke, +-12.7 mm).
    force_n : maximum |damper force| (load cell).
    voltage_min, voltage_max : commanded voltage range; commands are clamped to it.
    velocity_mps : maximum |piston velocity|.
    drift_m : maximum |interstory drift| of any floor of the numerical structure.
    timeout_steps : consecutive steps without a valid measurement that trip the run.
    """

    stroke_m: float = 0.0127
    force_n: float = 3000.0
    voltage_min: float = 0.0
    voltage_max: float = 5.0
    velocity_mps: float = 0.25
    drift_m: float = 0.08
    timeout_steps: int = 10

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise LimitsError(("limits", f.name), f"must be a finite number, got {v!r}")
            if f.name != "voltage_min" and v <= 0:
                raise LimitsError(("limits", f.name), f"must be > 0, got {v!r}")
        if self.voltage_min < 0 or self.voltage_min >= self.voltage_max:
            raise LimitsError(("limits", "voltage_min"),
                              f"must be in [0, voltage_max), got {self.voltage_min!r}")
        if int(self.timeout_steps) != self.timeout_steps:
            raise LimitsError(("limits", "timeout_steps"), f"must be an integer, got {self.timeout_steps!r}")

    def to_dict(self) -> dict:
        """The limits as a JSON-serialisable dict."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> Limits:
        """Build limits from a dict; unknown keys are an error naming the key."""
        return cls().tightened(d, check_hard=False)

    def tightened(self, overrides: dict | None, check_hard: bool = True) -> Limits:
        """These limits with per-experiment ``overrides`` applied, each within the hard limits.

        Parameters
        ----------
        overrides : dict
            Field name -> value. Unknown names, non-numbers, and values looser than the hard limit
            (larger, or for ``voltage_min`` smaller) raise `LimitsError` naming the field.
        check_hard : bool
            Check each override against ``self`` (the rig's hard limits).
        """
        hard = self if check_hard else None
        if overrides is None:
            return self
        if not isinstance(overrides, dict):
            raise LimitsError(("limits",), f"must be an object, got {type(overrides).__name__}")
        names = {f.name for f in fields(self)}
        for key, value in overrides.items():
            if key not in names:
                raise LimitsError(("limits", key), f"unknown limit (known: {', '.join(sorted(names))})")
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise LimitsError(("limits", key), f"must be a finite number, got {value!r}")
            if hard is not None:
                h = getattr(hard, key)
                if key == "voltage_min" and value < h:
                    raise LimitsError(("limits", key), f"{value} is below the rig's hard limit {h}")
                if key != "voltage_min" and value > h:
                    raise LimitsError(("limits", key), f"{value} exceeds the rig's hard limit {h}")
        return replace(self, **overrides)

    def clamp_voltage(self, v: float) -> float:
        """``v`` clamped to ``[voltage_min, voltage_max]`` (NaN becomes ``voltage_min``)."""
        if not v >= self.voltage_min:
            return self.voltage_min
        return self.voltage_max if v > self.voltage_max else v


@dataclass(frozen=True)
class LimitKey:
    """What one `Limits` field is, for forms and messages (``GET /api/v1/meta`` serves these).

    Attributes
    ----------
    key, unit, label : str
        The field, its SI unit, a label for a form.
    lower : bool
        A lower bound (``voltage_min``): tighter means higher. Every other limit is an upper bound.
    peak : str or None
        Short name of the envelope peak checked against it (``envelope_peaks``), None if none.
    shown_as : (float, str)
        How a value is written in messages: factor and unit (metres as mm).
    """

    key: str
    unit: str
    label: str
    lower: bool = False
    peak: str | None = None
    shown_as: tuple[float, str] = (1.0, "")


LIMIT_KEYS: tuple[LimitKey, ...] = (
    LimitKey("stroke_m", "m", "Stroke limit", peak="stroke", shown_as=(1e3, "mm")),
    LimitKey("force_n", "N", "Force limit", peak="force", shown_as=(1.0, "N")),
    LimitKey("voltage_min", "V", "Minimum voltage", lower=True, shown_as=(1.0, "V")),
    LimitKey("voltage_max", "V", "Maximum voltage", peak="voltage", shown_as=(1.0, "V")),
    LimitKey("velocity_mps", "m/s", "Velocity limit", peak="velocity", shown_as=(1.0, "m/s")),
    LimitKey("drift_m", "m", "Drift limit", peak="drift", shown_as=(1e3, "mm")),
    LimitKey("timeout_steps", "steps", "Measurement timeout", shown_as=(1.0, "steps")),
)
# the keys of `envelope_peaks`, each checked against the limit of the same name
PEAK_KEYS: tuple[str, ...] = tuple(k.key for k in LIMIT_KEYS if k.peak)
_LOWER_BOUNDS = frozenset(k.key for k in LIMIT_KEYS if k.lower)


def tightest_limits(*limits: Mapping | None) -> dict:
    """The one merge of limits: key by key the tightest of the given (partial) limit dicts.

    The lowest value of each key, the highest for a lower bound (``voltage_min``); a key only some
    of them give is the tightest of those. The backend merges with it the rig's hard limits over
    the engines advertising it, the lab's limits with a spec's overrides (what a claim hands the
    engine), and the effective limits the envelope check and ``GET /rigs`` report.

    Parameters
    ----------
    *limits : dict or None
        Limit name -> number; None counts as empty.

    Returns
    -------
    dict
        The merged limits (only the keys some argument has).
    """
    merged: dict = {}
    for one in limits:
        for key, value in (one or {}).items():
            mine = merged.get(key)
            if not isinstance(mine, int | float) or isinstance(mine, bool):
                merged[key] = value
            else:
                merged[key] = max(mine, value) if key in _LOWER_BOUNDS else min(mine, value)
    return merged


@dataclass(frozen=True)
class Trip:
    """Why and where a run was tripped. ``code`` is one of: stroke, force, velocity, drift,
    nonfinite, timeout, estop, abort, rig, overflow, error."""

    code: str
    reason: str
    step: int

    def to_dict(self) -> dict:
        return asdict(self)


class SafetyMonitor:
    """Checks each sample row against the limits; cheap enough for every loop step.

    Parameters
    ----------
    limits : Limits
        The effective limits of the run.
    """

    def __init__(self, limits: Limits):
        self.limits = limits
        self._stroke = limits.stroke_m
        self._force = limits.force_n
        self._vel = limits.velocity_mps
        self._drift = limits.drift_m
        self._ix = tuple(_IX[n] for n in ("xp", "f_d", "vp", "x1", "x2", "x3"))

    def check(self, row, step: int) -> Trip | None:
        """Return a `Trip` if ``row`` (a float64 row, or a memoryview of one) violates a limit or
        holds a NaN/inf, else ``None``."""
        # through a memoryview and Python floats: a third of the cost of numpy's row.sum() and
        # scalar indexing (about 1.5 us instead of 4.6 us a step, measured); NaN and inf propagate
        # through the sum, so one isfinite checks the whole row
        v = row if isinstance(row, memoryview) else memoryview(np.ascontiguousarray(row, dtype=np.float64))
        if not math.isfinite(sum(v)):
            bad = [i for i in range(len(v)) if not math.isfinite(v[i])]
            from rt_engine.core.channels import CHANNEL_NAMES

            names = ", ".join(CHANNEL_NAMES[i] for i in bad)
            return Trip("nonfinite", f"non-finite value in {names}", step)
        ixp, ifd, ivp, ix1, ix2, ix3 = self._ix
        xp = v[ixp]
        if abs(xp) > self._stroke:
            return Trip("stroke", f"piston stroke {xp * 1e3:.2f} mm beyond +-{self._stroke * 1e3:.2f} mm",
                        step)
        f = v[ifd]
        if abs(f) > self._force:
            return Trip("force", f"damper force {f:.0f} N beyond +-{self._force:.0f} N", step)
        vp = v[ivp]
        if abs(vp) > self._vel:
            return Trip("velocity", f"piston velocity {vp:.3f} m/s beyond +-{self._vel:.3f} m/s", step)
        x1 = v[ix1]
        x2 = v[ix2]
        d = max(abs(x1), abs(x2 - x1), abs(v[ix3] - x2))
        if d > self._drift:
            return Trip("drift", f"interstory drift {d * 1e3:.1f} mm beyond {self._drift * 1e3:.1f} mm", step)
        return None


def envelope_peaks(signals: np.ndarray) -> dict:
    """Peak values of a predicted run: stroke, force, velocity, max voltage, interstory drift."""
    s = np.asarray(signals, dtype=float)
    x = s[:, [_IX["x1"], _IX["x2"], _IX["x3"]]]
    drift = np.abs(np.diff(np.concatenate([np.zeros((len(s), 1)), x], axis=1), axis=1))
    return {
        "stroke_m": float(np.max(np.abs(s[:, _IX["xp"]]))),
        "force_n": float(np.max(np.abs(s[:, _IX["f_d"]]))),
        "velocity_mps": float(np.max(np.abs(s[:, _IX["vp"]]))),
        "voltage_max": float(np.max(s[:, _IX["v_cmd"]])),
        "drift_m": float(np.max(drift)),
    }


def envelope_violations(signals: np.ndarray, limits: Limits) -> list[str]:
    """Reasons a predicted run (signals of a virtual-rig run) would exceed ``limits``; empty if none."""
    out = []
    if not np.isfinite(signals).all():
        out.append("the prediction contains NaN/inf")
    return out + peak_violations(envelope_peaks(signals), limits)


def peak_violations(peaks: dict, limits: Limits) -> list[str]:
    """Reasons the peaks of a run (the dict of :func:`envelope_peaks`) exceed ``limits``; empty if none."""
    out = []
    for k in LIMIT_KEYS:
        if k.peak is None:
            continue
        lim = getattr(limits, k.key)
        if peaks[k.key] > lim:
            mult, unit = k.shown_as
            out.append(f"predicted {k.peak} {peaks[k.key] * mult:.4g} {unit} exceeds the limit "
                       f"{lim * mult:.4g} {unit}")
    return out
