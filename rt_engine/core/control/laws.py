"""The voltage laws: clipped QFT (Eq 40) and model-based QFT (Eq 41-49), as pinned in MODEL.md,
plus the baselines (uncontrolled = no damper, passive-off = 0 V, passive-on = Vmax).

The laws are numba-compiled scalar functions called once per loop step by the step kernel.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from numba import njit

from rt_engine.core.control import paper
from rt_engine.core.errors import FieldError
from rt_engine.core.model.fields import checked_kwargs

__all__ = [
    "LawError", "LawParams", "CONTROLLERS", "CONTROLLER_LABELS", "LAW_CODES", "clipped_voltage",
    "model_voltage", "LAW_UNCONTROLLED", "LAW_PASSIVE", "LAW_CLIPPED", "LAW_MODEL",
]

LAW_UNCONTROLLED, LAW_PASSIVE, LAW_CLIPPED, LAW_MODEL = 0, 1, 2, 3
CONTROLLERS = ("uncontrolled", "passive-off", "passive-on", "clipped-qft", "model-qft")
CONTROLLER_LABELS = {   # one line each, for choosing one (the browser's forms, GET /api/v1/meta)
    "uncontrolled": "uncontrolled (no damper)",
    "passive-off": "passive off (0 V)",
    "passive-on": "passive on (Vmax)",
    "clipped-qft": "clipped QFT (Eq 39)",
    "model-qft": "model-based QFT (Eq 50)",
}
LAW_CODES = {"uncontrolled": LAW_UNCONTROLLED, "passive-off": LAW_PASSIVE, "passive-on": LAW_PASSIVE,
             "clipped-qft": LAW_CLIPPED, "model-qft": LAW_MODEL}


class LawError(FieldError):
    """A law parameter is invalid; the message names it."""


@dataclass(frozen=True)
class LawParams:
    """Parameters of the two QFT laws (MODEL.md "Clipped QFT", "Model-based QFT").

    Parameters
    ----------
    sc : float
        Scale between the QFT design plant (Eq 37) and the structure, 175.1. Clipped law only.
    feedback_sign : int
        -1: negative feedback ``U_i = -G x1r`` (default); +1 flips it.
    coupling : bool
        Include the coupling terms ``c12 x2r' + k12 x2r`` (Eq 38/49).
    vmax : float
        Saturation voltage, 5 V.
    z0 : float
        Magnitude of the model law's z0 (1.11); its sign follows the first-floor velocity.
    c12, k12 : float
        Coupling damping (N s/m) and stiffness (N/m) of floor 1 to floor 2.
    """

    sc: float = paper.SC
    feedback_sign: int = -1
    coupling: bool = True
    vmax: float = 5.0
    z0: float = paper.Z0
    c12: float = paper.C12
    k12: float = paper.K12

    def __post_init__(self):
        for name in ("sc", "vmax", "z0", "c12", "k12"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
                raise LawError(("law", name), f"must be a number, got {v!r}")
            if not math.isfinite(v):
                raise LawError(("law", name), f"must be finite, got {v!r}")
            object.__setattr__(self, name, float(v))
        for name in ("sc", "vmax", "z0"):
            if getattr(self, name) <= 0:
                raise LawError(("law", name), f"must be > 0, got {getattr(self, name)!r}")
        if self.feedback_sign not in (-1, 1) or isinstance(self.feedback_sign, bool):
            raise LawError(("law", "feedback_sign"), f"must be -1 or +1, got {self.feedback_sign!r}")
        if not isinstance(self.coupling, (bool, np.bool_)):
            raise LawError(("law", "coupling"), f"must be true or false, got {self.coupling!r}")
        object.__setattr__(self, "feedback_sign", int(self.feedback_sign))
        object.__setattr__(self, "coupling", bool(self.coupling))

    def to_dict(self) -> dict:
        """Plain dict."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> LawParams:
        """Inverse of :meth:`to_dict`; missing keys take the defaults."""
        return cls(**checked_kwargs(cls, d, "law", LawError))


@njit(cache=True)
def clipped_voltage(gx1, x2, v2, f_meas, sc, fb_sign, coupling, c12, k12, s_f, vmax):
    """Clipped QFT (Eq 40): ``V = Vmax H((f_des - f_meas) f_meas)``.

    ``F_des = -fb_sign * sc * (G * x1r) + coupling * (c12 x2r' + k12 x2r)``, ``f_des = F_des / S_F``.

    Parameters
    ----------
    gx1 : float
        Controller output (G * x1r) at this step.
    x2, v2 : float
        Second-floor relative displacement and velocity.
    f_meas : float
        Measured damper force (N, damper scale).
    sc, fb_sign, coupling, c12, k12, s_f, vmax : float
        Law parameters (coupling 1.0 or 0.0).

    Returns
    -------
    v : float
        Commanded voltage (V).
    f_des : float
        Desired damper force (N, damper scale).
    """
    F_des = -fb_sign * sc * gx1 + coupling * (c12 * v2 + k12 * x2)
    f_des = F_des / s_f
    v = vmax if (f_des - f_meas) * f_meas > 0.0 else 0.0
    return v, f_des


@njit(cache=True)
def model_voltage(gx1, v1, x2, v2, fb_sign, coupling, c12, k12, s_f, z0mag, alpha_a, alpha_b, vmax):
    """Model-based QFT (Eq 41-49): ``V = clip((U_D - alpha_a) / alpha_b, 0, Vmax)``.

    ``z0 = z0mag * sgn(x1r')`` (``+z0mag`` when the velocity is exactly 0) and
    ``U_D = [z0mag * (-fb_sign) * (G * x1r) + coupling * (c12 x2r' + k12 x2r) / S_F] / z0``.

    Parameters
    ----------
    gx1 : float
        Controller output (G * x1r).
    v1, x2, v2 : float
        First-floor velocity, second-floor displacement and velocity (relative).
    fb_sign, coupling, c12, k12, s_f, z0mag, alpha_a, alpha_b, vmax : float
        Law and damper parameters.

    Returns
    -------
    v : float
        Commanded voltage (V).
    f_des : float
        The law's force demand at damper scale, ``z0 * U_D`` (N).
    """
    z0 = z0mag if v1 >= 0.0 else -z0mag
    ud = (z0mag * (-fb_sign) * gx1 + coupling * (c12 * v2 + k12 * x2) / s_f) / z0
    v = (ud - alpha_a) / alpha_b
    if v < 0.0:
        v = 0.0
    elif v > vmax:
        v = vmax
    return v, z0 * ud
