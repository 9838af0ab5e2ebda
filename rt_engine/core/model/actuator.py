"""Servo-hydraulic actuator G_xu with bumpless transfer (Eq 12-18) and the feedforward
compensator G_ff (Eq 19-25).

Each transfer function becomes a balanced state-space block; the bumpless combination
``y = y_V0 + (y_Vmax - y_V0) * w`` (Eq 12, 19) is taken on signals in the step kernel, with
``w = G_t V``. Block order in every stacked array: ``ff_V0, ff_Vmax, xu_V0, xu_Vmax``.
"""

from __future__ import annotations

import functools
import math
from dataclasses import asdict, dataclass, fields

import control
import numpy as np
from scipy import linalg, signal

from rt_engine.core.errors import FieldError
from rt_engine.core.model.fields import checked_kwargs

__all__ = ["ActuatorError", "ActuatorParams", "transfer_functions", "state_space_blocks", "BLOCK_NAMES"]

BLOCK_NAMES = ("ff_V0", "ff_Vmax", "xu_V0", "xu_Vmax")


class ActuatorError(FieldError):
    """An actuator/compensator parameter is invalid; the message names it."""


@dataclass(frozen=True)
class ActuatorParams:
    """The identified transfer functions, as printed (rad/s).

    G_xu(s) = k / ((s + p) (s^2 + b s + c)) for V0 (Eq 16) and Vmax (Eq 17);
    G_ff(s) = k (s + p)(s^2 + b s + c) / ((s + q)(s^2 + e s + f)) (Eq 23, 24);
    G_t(s) = (1/vmax) / (tau_t s + 1) (Eq 18), so w is in [0, 1] for V in [0, vmax].
    """

    xu0_k: float = 6118670.0
    xu0_p: float = 161.5
    xu0_b: float = 222.2
    xu0_c: float = 3.79e4
    xum_k: float = 4056971.0
    xum_p: float = 106.1
    xum_b: float = 221.0
    xum_c: float = 3.82e4
    ff0_k: float = 3375.0
    ff0_q: float = 2422.0
    ff0_e: float = 3333.0
    ff0_f: float = 8.527e6
    ffm_k: float = 3375.0
    ffm_q: float = 1590.0
    ffm_e: float = 3315.0
    ffm_f: float = 8.595e6
    tau_t: float = 0.0048
    vmax: float = 5.0

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
                raise ActuatorError(("actuator", f.name), f"must be a number, got {v!r}")
            if not (math.isfinite(v) and v > 0):
                raise ActuatorError(("actuator", f.name), f"must be finite and > 0, got {v!r}")
            object.__setattr__(self, f.name, float(v))

    def to_dict(self) -> dict:
        """Plain dict of the parameters."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> ActuatorParams:
        """Inverse of :meth:`to_dict`; unknown keys raise :class:`ActuatorError`."""
        return cls(**checked_kwargs(cls, d, "actuator", ActuatorError))


def _polys(p: ActuatorParams) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    def cubic(a, b, c):  # (s + a)(s^2 + b s + c)
        return np.polymul([1.0, a], [1.0, b, c])

    return {
        "ff_V0": (p.ff0_k * cubic(p.xu0_p, p.xu0_b, p.xu0_c), cubic(p.ff0_q, p.ff0_e, p.ff0_f)),
        "ff_Vmax": (p.ffm_k * cubic(p.xum_p, p.xum_b, p.xum_c), cubic(p.ffm_q, p.ffm_e, p.ffm_f)),
        "xu_V0": (np.array([p.xu0_k]), cubic(p.xu0_p, p.xu0_b, p.xu0_c)),
        "xu_Vmax": (np.array([p.xum_k]), cubic(p.xum_p, p.xum_b, p.xum_c)),
        "t": (np.array([1.0 / p.vmax]), np.array([p.tau_t, 1.0])),
    }


def transfer_functions(p: ActuatorParams | None = None) -> dict[str, control.TransferFunction]:
    """The five transfer functions as ``control.TransferFunction``.

    Parameters
    ----------
    p : ActuatorParams, optional

    Returns
    -------
    dict
        Keys ``ff_V0, ff_Vmax, xu_V0, xu_Vmax, t``.
    """
    return {k: control.tf(num, den) for k, (num, den) in _polys(p or ActuatorParams()).items()}


def state_space_blocks(p: ActuatorParams | None = None):
    """Stacked balanced third-order realisations of the four G_ff / G_xu blocks.

    Parameters
    ----------
    p : ActuatorParams, optional

    Returns
    -------
    A : ndarray, shape (4, 3, 3)
    B : ndarray, shape (4, 3)
    C : ndarray, shape (4, 3)
    D : ndarray, shape (4,)
        In :data:`BLOCK_NAMES` order. ``D`` is zero for the strictly proper G_xu blocks (and
        ``C B = C A B = 0`` there: relative degree 3, so ``x_p' = C A x`` exactly).
    """
    return tuple(a.copy() for a in _blocks(p or ActuatorParams()))


@functools.lru_cache(maxsize=256)   # a study builds the same few actuators thousands of times
def _blocks(p: ActuatorParams):
    polys = _polys(p)
    As, Bs, Cs, Ds = np.zeros((4, 3, 3)), np.zeros((4, 3)), np.zeros((4, 3)), np.zeros(4)
    for i, name in enumerate(BLOCK_NAMES):
        A, B, C, D = signal.tf2ss(*polys[name])
        _, (sc, _) = linalg.matrix_balance(A, permute=False, separate=True)
        T, Ti = np.diag(sc), np.diag(1.0 / sc)
        As[i], Bs[i], Cs[i], Ds[i] = Ti @ A @ T, (Ti @ B)[:, 0], (C @ T)[0], D[0, 0]
    return As, Bs, Cs, Ds
