"""Safety: rig limits as data, the per-step trip monitor, e-stop, and the pre-run envelope check.

A trip (limit exceeded, measurement timeout, NaN/inf, e-stop) ends a run ``aborted`` with the
reason and the step; the engine then commands voltage 0 and actuator hold. Voltage is never a
trip during a run: the command is clamped to ``[voltage_min, voltage_max]``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace

import numpy as np

from rt_engine.channels import CHANNEL_INDEX

__all__ = ["Limits", "LimitsError", "Trip", "SafetyMonitor", "EnvelopeError", "envelope_peaks",
           "envelope_violations"]

_IX = {n: CHANNEL_INDEX[n] for n in ("x1", "x2", "x3", "xp", "vp", "f_d", "v_cmd")}


class LimitsError(ValueError):
    """An invalid limit or an override beyond the rig's hard limit (names the field)."""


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
                raise LimitsError(f"limits.{f.name}: must be a finite number, got {v!r}")
            if f.name != "voltage_min" and v <= 0:
                raise LimitsError(f"limits.{f.name}: must be > 0, got {v!r}")
        if self.voltage_min < 0 or self.voltage_min >= self.voltage_max:
            raise LimitsError(f"limits.voltage_min: must be in [0, voltage_max), got {self.voltage_min!r}")
        if int(self.timeout_steps) != self.timeout_steps:
            raise LimitsError(f"limits.timeout_steps: must be an integer, got {self.timeout_steps!r}")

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
            raise LimitsError(f"limits: must be an object, got {type(overrides).__name__}")
        names = {f.name for f in fields(self)}
        for key, value in overrides.items():
            if key not in names:
                raise LimitsError(f"limits.{key}: unknown limit (known: {', '.join(sorted(names))})")
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise LimitsError(f"limits.{key}: must be a finite number, got {value!r}")
            if hard is not None:
                h = getattr(hard, key)
                if key == "voltage_min" and value < h:
                    raise LimitsError(f"limits.{key}: {value} is below the rig's hard limit {h}")
                if key != "voltage_min" and value > h:
                    raise LimitsError(f"limits.{key}: {value} exceeds the rig's hard limit {h}")
        return replace(self, **overrides)

    def clamp_voltage(self, v: float) -> float:
        """``v`` clamped to ``[voltage_min, voltage_max]`` (NaN becomes ``voltage_min``)."""
        if not v >= self.voltage_min:
            return self.voltage_min
        return self.voltage_max if v > self.voltage_max else v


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

    def check(self, row: np.ndarray, step: int) -> Trip | None:
        """Return a `Trip` if ``row`` violates a limit or holds a NaN/inf, else ``None``."""
        if not math.isfinite(row.sum()):
            bad = [i for i in range(row.shape[0]) if not math.isfinite(row[i])]
            from rt_engine.channels import CHANNEL_NAMES

            names = ", ".join(CHANNEL_NAMES[i] for i in bad)
            return Trip("nonfinite", f"non-finite value in {names}", step)
        xp = row[_IX["xp"]]
        if abs(xp) > self._stroke:
            return Trip("stroke", f"piston stroke {xp * 1e3:.2f} mm beyond +-{self._stroke * 1e3:.2f} mm",
                        step)
        f = row[_IX["f_d"]]
        if abs(f) > self._force:
            return Trip("force", f"damper force {f:.0f} N beyond +-{self._force:.0f} N", step)
        vp = row[_IX["vp"]]
        if abs(vp) > self._vel:
            return Trip("velocity", f"piston velocity {vp:.3f} m/s beyond +-{self._vel:.3f} m/s", step)
        x1 = row[_IX["x1"]]
        x2 = row[_IX["x2"]]
        d = max(abs(x1), abs(x2 - x1), abs(row[_IX["x3"]] - x2))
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
    peaks = envelope_peaks(signals)
    out = []
    if not np.isfinite(signals).all():
        out.append("the prediction contains NaN/inf")
    units = {"stroke_m": (1e3, "mm"), "force_n": (1.0, "N"), "velocity_mps": (1.0, "m/s"),
             "voltage_max": (1.0, "V"), "drift_m": (1e3, "mm")}
    for key, (mult, unit) in units.items():
        lim = getattr(limits, key)
        if peaks[key] > lim:
            out.append(f"predicted {key.split('_')[0]} {peaks[key] * mult:.4g} {unit} exceeds the limit "
                       f"{lim * mult:.4g} {unit}")
    return out
