"""QFT specifications with frequency-dependent weights.

Spec types (and their aliases) and the closed-loop function each bounds:

=====================  =====  =======================  ==========
type                   alias  function                 condition
=====================  =====  =======================  ==========
``stability``          W1     ``|L/(1+L)|``            ≤ W1
``sensitivity``        W2     ``|1/(1+L)|``            ≤ W2
``input_disturbance``  W3     ``|P/(1+L)|``            ≤ W3
``control_effort``     W4     ``|G/(1+L)|``            ≤ W4
``noise``              W5     ``|L/(1+L)|``            ≤ W5
``tracking``           W6     ``|F L/(1+L)|``          in [W6a, W6b]
``relative_disturbance``      ``|P/(1+L)| / |P|``      ≤ k
``input_effort``              ``|G P/(1+L)|``          ≤ W
=====================  =====  =======================  ==========

``relative_disturbance`` bounds the input-disturbance response relative to the same plant's open
loop: k < 1 asks the loop to *reduce* the response by that factor (per plant it is |1/(1+L)|, so
its bounds are those of ``sensitivity``). ``input_effort`` bounds the controller output per unit
input disturbance (it is |L/(1+L)| per plant: the bounds of ``stability`` with its own weight),
e.g. from an actuator's force capacity and a design disturbance amplitude.

For tracking, the feedback bound is the template-spread condition
``max|T|/min|T| ≤ W6b/W6a`` over the template; the prefilter F then places the band.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from rt_engine.core.qft.plant import DesignError

__all__ = ["Weight", "Spec", "SPEC_TYPES", "SAME_BOUNDS_AS", "parse_spec", "closed_loop"]

SPEC_TYPES = ("stability", "sensitivity", "input_disturbance", "control_effort", "noise", "tracking",
              "relative_disturbance", "input_effort")
# the spec types whose per-plant function (hence bounds) is another type's
SAME_BOUNDS_AS = {"relative_disturbance": "sensitivity", "input_effort": "stability"}
_ALIASES = {"w1": "stability", "robust_stability": "stability", "w2": "sensitivity",
            "output_disturbance": "sensitivity", "w3": "input_disturbance",
            "disturbance_rejection": "input_disturbance", "w4": "control_effort", "w5": "noise",
            "w6": "tracking", "disturbance_reduction": "relative_disturbance",
            "relative_input_disturbance": "relative_disturbance", "effort_input_disturbance": "input_effort"}


@dataclass
class Weight:
    """A positive weight W(ω): a constant, a log-log interpolated table, or |tf(jω)|.

    Parameters
    ----------
    kind : str
        ``"constant"``, ``"table"`` or ``"tf"``.
    data : dict
        ``{"value"}``, ``{"freq_hz", "value"}`` or ``{"num", "den"}`` (s in rad/s).
    """

    kind: str
    data: dict

    @classmethod
    def parse(cls, raw, field_name: str) -> Weight:
        """Build a weight from a number, ``{"table": [[f_hz, w], ...]}`` or ``{"num", "den"}``."""
        if isinstance(raw, bool):
            raise DesignError(f"{field_name}: expected a positive number or a weight object")
        if isinstance(raw, int | float):
            if not np.isfinite(raw) or raw <= 0:
                raise DesignError(f"{field_name}: weight must be positive and finite, got {raw}")
            return cls("constant", {"value": float(raw)})
        if isinstance(raw, Mapping) and "table" in raw:
            try:
                tab = np.asarray(raw["table"], dtype=float)
            except (TypeError, ValueError):
                raise DesignError(f"{field_name}.table: need [[freq_hz, value], ...]") from None
            if tab.ndim != 2 or tab.shape[1] != 2 or tab.shape[0] < 1:
                raise DesignError(f"{field_name}.table: need [[freq_hz, value], ...]")
            if np.any(tab <= 0) or not np.all(np.isfinite(tab)):
                raise DesignError(f"{field_name}.table: frequencies and weights must be positive")
            if np.any(np.diff(tab[:, 0]) <= 0):
                raise DesignError(f"{field_name}.table: frequencies must increase")
            return cls("table", {"freq_hz": tab[:, 0], "value": tab[:, 1]})
        if isinstance(raw, Mapping) and "num" in raw and "den" in raw:
            try:
                num = np.atleast_1d(np.asarray(raw["num"], dtype=float))
                den = np.atleast_1d(np.asarray(raw["den"], dtype=float))
            except (TypeError, ValueError):
                raise DesignError(f"{field_name}: num/den must be lists of numbers") from None
            if not np.any(num) or not np.any(den):
                raise DesignError(f"{field_name}: num and den must not be zero")
            w = cls("tf", {"num": num, "den": den})
            probe = w(np.logspace(-3, 5, 200))
            if not np.all(np.isfinite(probe)) or np.any(probe <= 0):
                raise DesignError(f"{field_name}: transfer-function weight must be positive on the jω axis")
            return w
        raise DesignError(f"{field_name}: expected a positive number, {{'table': ...}} or {{'num', 'den'}}")

    def __call__(self, omega) -> np.ndarray:
        """Weight magnitude at frequencies ``omega`` (rad/s)."""
        omega = np.asarray(omega, dtype=float)
        if self.kind == "constant":
            return np.full(omega.shape, self.data["value"])
        if self.kind == "table":
            f = omega / (2 * np.pi)
            with np.errstate(divide="ignore"):
                lf = np.log10(np.maximum(f, 1e-300))
            return 10 ** np.interp(lf, np.log10(self.data["freq_hz"]), np.log10(self.data["value"]))
        s = 1j * omega
        with np.errstate(all="ignore"):
            return np.abs(np.polyval(self.data["num"], s) / np.polyval(self.data["den"], s))

    def to_json(self):
        """JSON form (the input format)."""
        if self.kind == "constant":
            return self.data["value"]
        if self.kind == "table":
            return {"table": [[float(f), float(v)] for f, v in zip(self.data["freq_hz"], self.data["value"],
                                                                     strict=True)]}
        return {"num": self.data["num"].tolist(), "den": self.data["den"].tolist()}


@dataclass
class Spec:
    """One specification: a type and its weight(s).

    Parameters
    ----------
    type : str
        One of :data:`SPEC_TYPES`.
    weight : Weight
        Upper weight (W6b for tracking).
    lower : Weight, optional
        Lower weight W6a (tracking only).
    name : str
        Display name (default: the type).
    """

    type: str
    weight: Weight
    lower: Weight | None = None
    name: str = ""

    def __post_init__(self):
        if not self.name:
            self.name = self.type

    def to_json(self) -> dict:
        """JSON form (the input format)."""
        d = {"type": self.type, "name": self.name}
        if self.type == "tracking":
            d["upper"] = self.weight.to_json()
            d["lower"] = self.lower.to_json()
        else:
            d["weight"] = self.weight.to_json()
        return d


def parse_spec(raw, index: int) -> Spec:
    """Parse one spec object ``{"type": ..., "weight": ...}`` (tracking: ``"lower"``, ``"upper"``)."""
    fld = f"specs[{index}]"
    if not isinstance(raw, Mapping):
        raise DesignError(f"{fld}: expected an object with 'type' and 'weight'")
    typ = raw.get("type")
    if not isinstance(typ, str):
        raise DesignError(f"{fld}.type: missing; one of {', '.join(SPEC_TYPES)}")
    typ = _ALIASES.get(typ.lower(), typ.lower())
    if typ not in SPEC_TYPES:
        raise DesignError(f"{fld}.type: unknown spec type {raw.get('type')!r}; "
                          f"one of {', '.join(SPEC_TYPES)}")
    name = raw.get("name") or typ
    if not isinstance(name, str):
        raise DesignError(f"{fld}.name: must be a string")
    if typ == "tracking":
        for key in ("lower", "upper"):
            if key not in raw:
                raise DesignError(f"{fld}.{key}: tracking needs 'lower' (W6a) and 'upper' (W6b) weights")
        up = Weight.parse(raw["upper"], f"{fld}.upper")
        lo = Weight.parse(raw["lower"], f"{fld}.lower")
        probe = np.logspace(-3, 5, 200)
        if np.any(lo(probe) >= up(probe)):
            raise DesignError(f"{fld}.lower: must be below 'upper' at every frequency")
        return Spec(typ, up, lo, name)
    if "weight" not in raw:
        raise DesignError(f"{fld}.weight: missing")
    return Spec(typ, Weight.parse(raw["weight"], f"{fld}.weight"), None, name)


def closed_loop(spec_type: str, P: np.ndarray, G: np.ndarray) -> np.ndarray:
    """Magnitude of the closed-loop function a spec bounds (tracking: |L/(1+L)|, without F).

    Parameters
    ----------
    spec_type : str
        One of :data:`SPEC_TYPES`.
    P, G : ndarray
        Plant and controller responses (broadcastable).
    """
    L = P * G
    spec_type = SAME_BOUNDS_AS.get(spec_type, spec_type)
    with np.errstate(all="ignore"):
        if spec_type in ("stability", "noise", "tracking"):
            return np.abs(L / (1 + L))
        if spec_type == "sensitivity":
            return np.abs(1 / (1 + L))
        if spec_type == "input_disturbance":
            return np.abs(P / (1 + L))
        if spec_type == "control_effort":
            return np.abs(G / (1 + L)) * np.ones_like(P.real)
    raise DesignError(f"spec type: unknown {spec_type!r}")
