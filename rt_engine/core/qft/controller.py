"""The controller (and prefilter) as gain, zeros, poles and an optional delay.

``G(s) = gain · ∏(s − z_i) / ∏(s − p_i) · e^{−s·delay}`` (root form, as Eq 39/50 print).
Complex zeros/poles must come in conjugate pairs. Export to / import from
``control.TransferFunction``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from rt_engine.core.qft.plant import DesignError

__all__ = ["Zpk", "parse_roots"]


def parse_roots(raw, field_name: str) -> np.ndarray:
    """Roots from a JSON list: numbers or ``[re, im]`` pairs (each complex root listed once)."""
    if raw is None:
        return np.zeros(0, dtype=complex)
    if not isinstance(raw, list | tuple | np.ndarray):
        raise DesignError(f"{field_name}: expected a list of roots (number or [re, im])")
    out = []
    for i, v in enumerate(raw):
        if isinstance(v, bool):
            raise DesignError(f"{field_name}[{i}]: expected a number or [re, im]")
        if isinstance(v, int | float | complex | np.number):
            out.append(complex(v))
        elif isinstance(v, list | tuple) and len(v) == 2 and all(
                isinstance(x, int | float) and not isinstance(x, bool) for x in v):
            out.append(complex(v[0], v[1]))
        else:
            raise DesignError(f"{field_name}[{i}]: expected a number or [re, im]")
    arr = np.array(out, dtype=complex)
    if not np.all(np.isfinite(arr)):
        raise DesignError(f"{field_name}: roots must be finite")
    if not _conjugate_closed(arr):
        raise DesignError(f"{field_name}: complex roots must come in conjugate pairs")
    return arr


def _same_roots(a: np.ndarray, b: np.ndarray) -> bool:
    if a.size != b.size:
        return False
    return bool(np.allclose(np.sort_complex(a), np.sort_complex(b), rtol=1e-9, atol=1e-12))


def _conjugate_closed(r: np.ndarray) -> bool:
    cplx = r[np.abs(r.imag) > 1e-9 * np.maximum(1.0, np.abs(r))]
    if cplx.size == 0:
        return True
    a = np.sort_complex(cplx)
    b = np.sort_complex(np.conj(cplx))
    return bool(np.allclose(a, b, rtol=1e-6, atol=1e-9))


@dataclass
class Zpk:
    """A proper LTI controller in root form.

    Parameters
    ----------
    gain : float
        Root-form gain k.
    zeros, poles : array_like of complex
        Conjugate-closed roots (rad/s).
    delay : float
        Input delay (s), ≥ 0.
    elements : tuple of dict
        Optional loop-shaping element list with stable ids (see :mod:`rt_engine.core.qft.shaping`);
        when set, ``zeros``/``poles`` are the concatenation of the elements' roots.
    """

    gain: float
    zeros: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=complex))
    poles: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=complex))
    delay: float = 0.0
    elements: tuple = field(default=(), compare=False, repr=False)

    def __post_init__(self):
        self.zeros = np.asarray(self.zeros, dtype=complex).ravel()
        self.poles = np.asarray(self.poles, dtype=complex).ravel()
        self.gain = float(self.gain)
        self.delay = float(self.delay)
        if not np.isfinite(self.gain):
            raise DesignError("controller.gain: must be finite")
        if not np.isfinite(self.delay) or self.delay < 0:
            raise DesignError("controller.delay: must be >= 0")
        if self.zeros.size > self.poles.size:
            raise DesignError(f"controller: improper ({self.zeros.size} zeros > {self.poles.size} poles)")
        if not (_conjugate_closed(self.zeros) and _conjugate_closed(self.poles)):
            raise DesignError("controller: complex zeros/poles must come in conjugate pairs")

    # ---------------------------------------------------------------- evaluation
    def response(self, omega) -> np.ndarray:
        """G(jω) on an array of frequencies (rad/s)."""
        s = 1j * np.asarray(omega, dtype=float)
        out = np.full(s.shape, self.gain, dtype=complex)
        for z in self.zeros:
            out = out * (s - z)
        with np.errstate(all="ignore"):
            for p in self.poles:
                out = out / (s - p)
        if self.delay:
            out = out * np.exp(-s * self.delay)
        return out

    def num_den(self) -> tuple[np.ndarray, np.ndarray]:
        """Real polynomial coefficients (highest power first), delay excluded."""
        num = self.gain * np.real(np.poly(self.zeros)) if self.zeros.size else np.array([self.gain])
        den = np.real(np.poly(self.poles)) if self.poles.size else np.array([1.0])
        return np.atleast_1d(num), np.atleast_1d(den)

    def hf_gain(self, omega_hf: float) -> float:
        """High-frequency gain: sup of |G(jω)| for ω ≥ omega_hf (grid to 10⁴·omega_hf and ω → ∞)."""
        w = omega_hf * np.logspace(0, 4, 41)
        g = np.abs(self.response(w))
        lim = abs(self.gain) if self.zeros.size == self.poles.size else 0.0
        return float(max(np.max(g), lim))

    # ---------------------------------------------------------------- conversions
    def to_json(self) -> dict:
        """``{"gain", "zeros", "poles", "delay"}`` with complex roots as [re, im]."""
        def enc(r):
            return [float(x.real) if abs(x.imag) == 0 else [float(x.real), float(x.imag)] for x in r]
        out = {"gain": self.gain, "zeros": enc(self.zeros), "poles": enc(self.poles), "delay": self.delay}
        if self.elements:
            out["elements"] = [dict(e) for e in self.elements]
        return out

    @classmethod
    def from_json(cls, raw, field_name: str = "controller") -> Zpk:
        """Parse ``{"gain", "zeros", "poles", "delay"?}`` (or ``{"num", "den"}``)."""
        if not isinstance(raw, Mapping):
            raise DesignError(f"{field_name}: expected an object with gain, zeros, poles")
        unknown = set(raw) - {"gain", "zeros", "poles", "delay", "num", "den", "hf_gain", "hf_gain_db",
                               "elements"}
        if unknown:
            raise DesignError(f"{field_name}.{sorted(unknown)[0]}: unknown field")
        delay = raw.get("delay", 0.0) or 0.0
        if isinstance(delay, bool) or not isinstance(delay, int | float):
            raise DesignError(f"{field_name}.delay: must be a number >= 0")
        if "gain" not in raw and ("num" in raw or "den" in raw):
            try:
                num = np.atleast_1d(np.asarray(raw.get("num"), dtype=float))
                den = np.atleast_1d(np.asarray(raw.get("den"), dtype=float))
            except (TypeError, ValueError):
                raise DesignError(f"{field_name}: num/den must be lists of numbers") from None
            try:
                return cls.from_num_den(num, den, delay)
            except DesignError as exc:
                raise DesignError(f"{field_name}: {exc}") from None
        gain = raw.get("gain")
        if isinstance(gain, bool) or not isinstance(gain, int | float):
            raise DesignError(f"{field_name}.gain: must be a number")
        zeros = parse_roots(raw.get("zeros", []), f"{field_name}.zeros")
        poles = parse_roots(raw.get("poles", []), f"{field_name}.poles")
        if raw.get("elements"):
            from rt_engine.core.qft.shaping import from_elements

            G = from_elements(gain, raw["elements"], float(delay), f"{field_name}.elements")
            for given, built, key in ((zeros, G.zeros, "zeros"), (poles, G.poles, "poles")):
                if ("zeros" in raw if key == "zeros" else "poles" in raw) and not _same_roots(given, built):
                    raise DesignError(f"{field_name}.elements: do not match {field_name}.{key} "
                                      "(send one or the other)")
            return G
        if zeros.size > poles.size:
            raise DesignError(f"{field_name}: improper ({zeros.size} zeros > {poles.size} poles)")
        return cls(float(gain), zeros, poles, float(delay))

    @classmethod
    def from_num_den(cls, num: Sequence[float], den: Sequence[float], delay: float = 0.0) -> Zpk:
        """From polynomial coefficients (highest power first)."""
        num = np.trim_zeros(np.atleast_1d(np.asarray(num, dtype=float)), "f")
        den = np.trim_zeros(np.atleast_1d(np.asarray(den, dtype=float)), "f")
        if den.size == 0:
            raise DesignError("den: must not be zero")
        if num.size == 0:
            return cls(0.0, [], np.roots(den), delay)
        if num.size > den.size:
            raise DesignError("improper transfer function (numerator degree above denominator)")
        return cls(num[0] / den[0], np.roots(num), np.roots(den), delay)

    def to_tf(self):
        """Export as ``control.TransferFunction`` (delay dropped; see :attr:`delay`)."""
        import control

        num, den = self.num_den()
        return control.tf(num, den)

    @classmethod
    def from_tf(cls, tf, delay: float = 0.0) -> Zpk:
        """Import a SISO ``control.TransferFunction``."""
        if tf.ninputs != 1 or tf.noutputs != 1:
            raise DesignError("controller: only SISO transfer functions")
        if not tf.isctime():
            raise DesignError("controller: only continuous-time transfer functions")
        return cls.from_num_den(np.asarray(tf.num[0][0], float), np.asarray(tf.den[0][0], float), delay)
