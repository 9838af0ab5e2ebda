"""The MR damper (RD-1005): Bouc-Wen model (Eq 9-10) with the first-order voltage filter (Eq 11).

The force and the state derivatives are numba-compiled scalar functions so that the coupled
step kernel (``rt_engine.core.hybrid``) and the tests call the very same code.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import numpy as np
from numba import njit

from rt_engine.core.errors import FieldError
from rt_engine.core.model.fields import checked_kwargs

__all__ = [
    "DamperError", "BoucWenParams", "z_bound", "bw_force", "bw_zdot", "filter_udot",
    "drive_damper", "S_L_DEFAULT", "S_F_DEFAULT",
]

S_L_DEFAULT = 7.25    # first-floor drift / piston displacement
S_F_DEFAULT = 60.0    # structure force / damper force


class DamperError(FieldError):
    """A damper parameter is invalid; the message names it."""


@dataclass(frozen=True)
class BoucWenParams:
    """Identified parameters of the paper's damper (units as printed, SI).

    ``alpha_a`` N, ``alpha_b`` N/V, ``c0a`` N s/m, ``c0b`` N s/(m V), ``k0a`` N/m, ``k0b`` N/(m V),
    ``x0`` m, ``gamma`` and ``beta`` 1/m^2, ``A`` 1/m, ``n`` (-), ``eta`` 1/s.
    """

    alpha_a: float = 33.27
    alpha_b: float = 182.65
    c0a: float = 754.41
    c0b: float = 712.73
    k0a: float = 1137.57
    k0b: float = 1443.50
    x0: float = 0.0
    gamma: float = 4209.8
    beta: float = 4205.2
    A: float = 10246.0
    n: float = 2.0
    eta: float = 57.0

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
                raise DamperError(("damper", f.name), f"must be a number, got {v!r}")
            if not math.isfinite(v):
                raise DamperError(("damper", f.name), f"must be finite, got {v!r}")
            object.__setattr__(self, f.name, float(v))
            if f.name != "x0" and v < 0:
                raise DamperError(("damper", f.name), f"must be >= 0, got {v!r}")
        if self.n < 1:
            raise DamperError(("damper", "n"), f"must be >= 1, got {self.n!r}")
        if self.eta <= 0:
            raise DamperError(("damper", "eta"), f"must be > 0, got {self.eta!r}")
        if self.gamma + self.beta <= 0:
            raise DamperError(("damper", "gamma"), "damper.gamma + damper.beta must be > 0 (bounded z)")

    def to_dict(self) -> dict:
        """Plain dict of the parameters."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> BoucWenParams:
        """Inverse of :meth:`to_dict`; unknown keys raise :class:`DamperError`."""
        return cls(**checked_kwargs(cls, d, "damper", DamperError))

    def as_array(self) -> np.ndarray:
        """Flat float64 vector in field order (the kernel's layout, see ``hybrid``)."""
        return np.array([getattr(self, f.name) for f in fields(self)], dtype=np.float64)


def z_bound(p: BoucWenParams) -> float:
    """The bound of the evolutionary variable, ``|z| <= (A / (beta + gamma))^(1/n)``.

    Parameters
    ----------
    p : BoucWenParams

    Returns
    -------
    float
        1.1034 for the paper's parameters (the paper's z0 = 1.11).
    """
    return (p.A / (p.beta + p.gamma)) ** (1.0 / p.n)


@njit(cache=True)
def bw_force(xp, vp, z, u, bw):
    """Damper force (Eq 9) in N; ``bw`` is ``BoucWenParams.as_array()``.

    Parameters
    ----------
    xp, vp : float
        Piston displacement (m) and velocity (m/s).
    z : float
        Bouc-Wen evolutionary variable.
    u : float
        Filtered voltage (V).
    bw : ndarray
        Parameter vector.

    Returns
    -------
    float
    """
    return (bw[2] + bw[3] * u) * vp + (bw[4] + bw[5] * u) * (xp - bw[6]) + (bw[0] + bw[1] * u) * z


@njit(cache=True)
def bw_zdot(vp, z, bw):
    """Eq 10: ``z' = -gamma |vp| z |z|^(n-1) - beta vp |z|^n + A vp``.

    Parameters
    ----------
    vp : float
        Piston velocity (m/s).
    z : float
    bw : ndarray
        Parameter vector.

    Returns
    -------
    float
    """
    n = bw[10]
    az = abs(z)
    if n == 2.0:
        azn1 = az
        azn = az * az
    else:
        azn1 = az ** (n - 1.0)
        azn = az ** n
    return -bw[7] * abs(vp) * z * azn1 - bw[8] * vp * azn + bw[9] * vp


@njit(cache=True)
def filter_udot(u, v, bw):
    """Eq 11: ``u' = -eta (u - v)``.

    Parameters
    ----------
    u, v : float
        Filtered and commanded voltage (V).
    bw : ndarray
        Parameter vector.

    Returns
    -------
    float
    """
    return -bw[11] * (u - v)


@njit(cache=True)
def _drive(t, xp, vp, v, bw, z0, u0, out_f, out_z, out_u):
    z = z0
    u = u0
    n = t.shape[0]
    for k in range(n):
        out_f[k] = bw_force(xp[k], vp[k], z, u, bw)
        out_z[k] = z
        out_u[k] = u
        if k == n - 1:
            break
        h = t[k + 1] - t[k]
        vm = 0.5 * (vp[k] + vp[k + 1])
        k1z = bw_zdot(vp[k], z, bw)
        k1u = filter_udot(u, v[k], bw)
        k2z = bw_zdot(vm, z + 0.5 * h * k1z, bw)
        k2u = filter_udot(u + 0.5 * h * k1u, v[k], bw)
        k3z = bw_zdot(vm, z + 0.5 * h * k2z, bw)
        k3u = filter_udot(u + 0.5 * h * k2u, v[k], bw)
        k4z = bw_zdot(vp[k + 1], z + h * k3z, bw)
        k4u = filter_udot(u + h * k3u, v[k], bw)
        z += h / 6.0 * (k1z + 2 * k2z + 2 * k3z + k4z)
        u += h / 6.0 * (k1u + 2 * k2u + 2 * k3u + k4u)


def drive_damper(t, xp, vp, v, params: BoucWenParams | None = None, z0: float = 0.0, u0: float = 0.0):
    """Force of the damper under a prescribed piston motion and voltage (RK4 on z and u).

    The voltage is held over each interval; the velocity is interpolated linearly at the half
    step. This is the identification-test setting of the paper's Fig. 5 and 6.

    Parameters
    ----------
    t, xp, vp, v : array_like, shape (n,)
        Time (s), piston displacement (m), velocity (m/s), commanded voltage (V).
    params : BoucWenParams, optional
    z0, u0 : float
        Initial z and filtered voltage.

    Returns
    -------
    f, z, u : ndarray, shape (n,)
    """
    params = params or BoucWenParams()
    arrs = [np.ascontiguousarray(a, dtype=np.float64) for a in (t, xp, vp, v)]
    n = arrs[0].shape[0]
    for name, a in zip(("t", "xp", "vp", "v"), arrs, strict=True):
        if a.shape != (n,):
            raise DamperError((name,), f"shape {a.shape}, expected ({n},)")
        if not np.all(np.isfinite(a)):
            raise DamperError((name,), "contains NaN or infinite values")
    f, z, u = np.empty(n), np.empty(n), np.empty(n)
    _drive(*arrs, params.as_array(), float(z0), float(u0), f, z, u)
    return f, z, u
