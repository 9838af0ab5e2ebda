"""Controllers as data: a transfer function (gain, zeros, poles) and its discrete-time block.

``ControllerTF`` is checked on construction (finite, proper, conjugate pairs), round-trips to a
JSON dict (complex numbers as ``[re, im]``) and to ``control.TransferFunction``, and is
discretised at the loop step into ``DiscreteController`` (state space, method named).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import control
import numpy as np
from scipy import signal

from rt_engine.core.control import paper
from rt_engine.core.errors import FieldError

__all__ = [
    "ControllerError", "ControllerTF", "DiscreteController", "DISCRETISATION_METHODS",
    "paper_controller", "PAPER_CONTROLLERS",
]

# our name -> scipy.signal.cont2discrete method
DISCRETISATION_METHODS = {"tustin": "bilinear", "zoh": "zoh", "foh": "foh", "backward": "backward_diff"}


class ControllerError(FieldError):
    """A controller description is invalid; the message names the field."""


def _complex_list(values, name: str) -> tuple[complex, ...]:
    if isinstance(values, (str, bytes)) or not hasattr(values, "__iter__"):
        raise ControllerError((name,), f"must be a list of numbers or [re, im] pairs, got {values!r}")
    out = []
    for i, v in enumerate(values):
        if isinstance(v, (list, tuple)):
            if len(v) != 2:
                raise ControllerError((name, i), f"a complex number is [re, im], got {v!r}")
            v = complex(_real(v[0], (name, i, 0)), _real(v[1], (name, i, 1)))
        elif isinstance(v, (complex, np.complexfloating)):
            v = complex(v)
        else:
            v = complex(_real(v, (name, i)), 0.0)
        if not (math.isfinite(v.real) and math.isfinite(v.imag)):
            raise ControllerError((name, i), f"must be finite, got {v!r}")
        out.append(v)
    return tuple(out)


def _real(v, loc: tuple) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
        raise ControllerError(loc, f"must be a number, got {v!r}")
    return float(v)


def _check_pairs(roots: tuple[complex, ...], name: str) -> None:
    tol = 1e-9
    cplx = [r for r in roots if abs(r.imag) > tol * max(1.0, abs(r))]
    used = [False] * len(cplx)
    for i, r in enumerate(cplx):
        if used[i]:
            continue
        for j in range(i + 1, len(cplx)):
            if not used[j] and abs(cplx[j] - r.conjugate()) <= 1e-7 * max(1.0, abs(r)):
                used[i] = used[j] = True
                break
        else:
            raise ControllerError((name,), f"complex value {r} has no conjugate partner")


@dataclass(frozen=True)
class ControllerTF:
    """``G(s) = gain * prod(s - zeros) / prod(s - poles)`` (continuous time, rad/s).

    Parameters
    ----------
    gain : float
        Finite, nonzero.
    zeros, poles : sequence of complex
        Finite; complex values in conjugate pairs; ``len(zeros) <= len(poles)`` (proper).

    Raises
    ------
    ControllerError
        Naming ``gain``, ``zeros`` or ``poles`` and the reason.
    """

    gain: float
    zeros: tuple[complex, ...] = ()
    poles: tuple[complex, ...] = ()

    def __post_init__(self):
        g = _real(self.gain, ("gain",))
        if not math.isfinite(g) or g == 0.0:
            raise ControllerError(("gain",), f"must be finite and nonzero, got {self.gain!r}")
        zeros = _complex_list(self.zeros, "zeros")
        poles = _complex_list(self.poles, "poles")
        if len(zeros) > len(poles):
            raise ControllerError(
                ("zeros",), f"improper controller ({len(zeros)} zeros > {len(poles)} poles); "
                "a causal block needs at most as many zeros as poles")
        _check_pairs(zeros, "zeros")
        _check_pairs(poles, "poles")
        object.__setattr__(self, "gain", g)
        object.__setattr__(self, "zeros", zeros)
        object.__setattr__(self, "poles", poles)

    # --- conversions -------------------------------------------------------------------
    def to_dict(self) -> dict:
        """JSON dict: real roots as floats, complex ones as ``[re, im]``."""
        def enc(r: complex):
            return r.real if r.imag == 0.0 else [r.real, r.imag]
        return {"gain": self.gain, "zeros": [enc(z) for z in self.zeros],
                "poles": [enc(p) for p in self.poles]}

    @classmethod
    def from_dict(cls, d: dict) -> ControllerTF:
        """Inverse of :meth:`to_dict` (missing zeros/poles mean none)."""
        if not isinstance(d, dict):
            raise ControllerError(("controller_tf",), f"must be an object with gain, zeros, poles, got {d!r}")
        unknown = set(d) - {"gain", "zeros", "poles"}
        if unknown:
            raise ControllerError(("controller_tf",), f"unknown field(s) {sorted(unknown)}")
        if "gain" not in d:
            raise ControllerError(("gain",), "missing")
        return cls(d["gain"], d.get("zeros", ()), d.get("poles", ()))

    def to_tf(self) -> control.TransferFunction:
        """As a ``control.TransferFunction`` (real coefficients)."""
        num = self.gain * np.real(np.poly(self.zeros)) if self.zeros else np.array([self.gain])
        den = np.real(np.poly(self.poles)) if self.poles else np.array([1.0])
        return control.tf(num, den)

    @classmethod
    def from_tf(cls, tf: control.TransferFunction) -> ControllerTF:
        """From a SISO continuous ``control.TransferFunction``."""
        if tf.ninputs != 1 or tf.noutputs != 1:
            raise ControllerError(("controller_tf",), "must be SISO")
        if tf.dt not in (0, None):
            raise ControllerError(("controller_tf",), "must be continuous time (dt = 0)")
        num = np.atleast_1d(np.trim_zeros(np.asarray(tf.num[0][0], float), "f"))
        den = np.atleast_1d(np.trim_zeros(np.asarray(tf.den[0][0], float), "f"))
        if num.size == 0:
            raise ControllerError(("gain",), "the transfer function is zero")
        return cls(float(num[0] / den[0]), tuple(np.roots(num)), tuple(np.roots(den)))

    def dcgain(self) -> float:
        """G(0) (inf if a pole is at the origin)."""
        return float(np.real(control.dcgain(self.to_tf())))

    def discretise(self, dt: float, method: str = "tustin") -> DiscreteController:
        """Discrete-time state-space block at step ``dt``.

        Parameters
        ----------
        dt : float
            Sampling period in s (> 0).
        method : str
            One of :data:`DISCRETISATION_METHODS` (``tustin`` = bilinear, no prewarping).

        Returns
        -------
        DiscreteController
        """
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise ControllerError(("dt",), f"must be a finite number > 0, got {dt!r}")
        if method not in DISCRETISATION_METHODS:
            raise ControllerError(("discretisation",), f"unknown method {method!r}; choose from "
                                  f"{sorted(DISCRETISATION_METHODS)}")
        Ad, Bd, Cd, Dd = _discrete_blocks(self, float(dt), method)
        return DiscreteController(Ad.copy(), Bd.copy(), Cd.copy(), Dd, dt, method)


@functools.lru_cache(maxsize=256)   # a study builds the same few controllers thousands of times
def _discrete_blocks(tf: ControllerTF, dt: float, method: str):
    if len(tf.poles) == 0:
        return np.zeros((0, 0)), np.zeros(0), np.zeros(0), tf.gain
    A, B, C, D = signal.zpk2ss(np.array(tf.zeros, complex), np.array(tf.poles, complex), tf.gain)
    A, B, C, D = (np.real(M).astype(float) for M in (A, B, C, D))
    Ad, Bd, Cd, Dd, _ = signal.cont2discrete((A, B, C, D), dt, method=DISCRETISATION_METHODS[method])
    return Ad, Bd[:, 0].copy(), Cd[0].copy(), float(Dd[0, 0])


@dataclass(frozen=True)
class DiscreteController:
    """``x[k+1] = Ad x[k] + Bd e[k]``, ``y[k] = Cd x[k] + Dd e[k]`` at step ``dt``."""

    Ad: np.ndarray
    Bd: np.ndarray
    Cd: np.ndarray
    Dd: float
    dt: float
    method: str

    @property
    def order(self) -> int:
        """Number of states."""
        return self.Bd.shape[0]

    def response(self, e: np.ndarray) -> np.ndarray:
        """Output for an input sequence from zero state (a reference implementation for tests)."""
        x = np.zeros(self.order)
        y = np.empty(len(e))
        for k, ek in enumerate(np.asarray(e, float)):
            y[k] = self.Cd @ x + self.Dd * ek
            x = self.Ad @ x + self.Bd * ek
        return y


PAPER_CONTROLLERS = {
    "clipped-qft": ControllerTF(paper.EQ39_GAIN, tuple(paper.EQ39_ZEROS), tuple(paper.EQ39_POLES)),
    "model-qft": ControllerTF(paper.EQ50_GAIN, tuple(paper.EQ50_ZEROS), tuple(paper.EQ50_POLES)),
}


def paper_controller(name: str) -> ControllerTF:
    """The paper's controller for a law: Eq 39 for ``clipped-qft``, Eq 50 for ``model-qft``."""
    try:
        return PAPER_CONTROLLERS[name]
    except KeyError:
        raise ControllerError(("controller",), f"no paper controller for {name!r}; "
                              f"choose from {sorted(PAPER_CONTROLLERS)}") from None
