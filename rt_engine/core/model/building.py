"""The 3-story building of the paper (Eq 4-8, 26-28): M, C, K, state space and modal data.

Reading pinned in MODEL.md: SI units, K as printed x 1000 (the printed numbers are kN/m),
coordinates relative to the ground, and the damper force entering as in Eq 4/34
(``M x'' + C x' + K x = G_s F - M L_s x_g''`` with ``G_s = [-1, 0, 0]``; Eq 28's ``B`` sign is
not used).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields

import numpy as np

from rt_engine.core.model.fields import checked_kwargs

__all__ = [
    "BuildingError", "Building", "StructureParams", "story_matrices", "M_PRINTED", "C_PRINTED",
    "K_PRINTED", "K_SCALE", "G_S", "L_S", "G_ACCEL",
]

M_PRINTED = np.diag([20253.0, 20253.0, 20253.0])                       # kg (Eq 5)
C_PRINTED = np.array([[7243.2, -2070.0, 0.0],
                      [-2070.0, 4138.2, -2070.0],
                      [0.0, -2070.0, 2070.0]])                         # N s/m (Eq 6)
K_PRINTED = np.array([[9932.0, -5661.0, 0.0],
                      [-5661.0, 11338.0, -5661.0],
                      [0.0, -5661.0, 5661.0]])                         # printed (kN/m, Eq 7)
K_SCALE = 1000.0                                                      # printed K -> N/m
G_S = np.array([-1.0, 0.0, 0.0])                                      # Eq 8
L_S = np.array([1.0, 1.0, 1.0])
G_ACCEL = 9.80665                                                     # m/s^2


class BuildingError(ValueError):
    """A building matrix is malformed; the message names the matrix and the reason."""


def _matrix(data, name: str, shape: tuple[int, ...]) -> np.ndarray:
    try:
        arr = np.array(data, dtype=float)
    except (TypeError, ValueError) as exc:
        raise BuildingError(f"{name}: not a numeric array ({exc})") from None
    if arr.shape != shape:
        raise BuildingError(f"{name}: shape {arr.shape}, expected {shape}")
    if not np.all(np.isfinite(arr)):
        raise BuildingError(f"{name}: contains NaN or infinite values")
    return arr


@dataclass(frozen=True)
class Building:
    """A linear 3-DOF shear building, checked on construction.

    Parameters
    ----------
    M, C, K : array_like, shape (3, 3)
        Mass (kg), damping (N s/m) and stiffness (N/m) matrices. ``M`` must be diagonal and
        positive, ``C`` and ``K`` symmetric, ``K`` positive definite, ``C`` positive semidefinite.
    Gs, Ls : array_like, shape (3,)
        Force and ground-motion influence vectors of Eq 4.

    Raises
    ------
    BuildingError
        Naming the bad matrix and why.
    """

    M: np.ndarray = field(default_factory=lambda: M_PRINTED.copy())
    C: np.ndarray = field(default_factory=lambda: C_PRINTED.copy())
    K: np.ndarray = field(default_factory=lambda: K_PRINTED * K_SCALE)
    Gs: np.ndarray = field(default_factory=lambda: G_S.copy())
    Ls: np.ndarray = field(default_factory=lambda: L_S.copy())

    def __post_init__(self):
        M = _matrix(self.M, "M", (3, 3))
        C = _matrix(self.C, "C", (3, 3))
        K = _matrix(self.K, "K", (3, 3))
        Gs = _matrix(self.Gs, "Gs", (3,))
        Ls = _matrix(self.Ls, "Ls", (3,))
        if np.any(M - np.diag(np.diag(M))):
            raise BuildingError("M: must be diagonal (lumped floor masses)")
        if np.any(np.diag(M) <= 0):
            raise BuildingError("M: floor masses must be > 0")
        for name, X in (("C", C), ("K", K)):
            if not np.allclose(X, X.T, rtol=1e-12, atol=0.0):
                raise BuildingError(f"{name}: must be symmetric")
        if np.min(np.linalg.eigvalsh(K)) <= 0:
            raise BuildingError("K: must be positive definite")
        if np.min(np.linalg.eigvalsh(C)) < -1e-9 * np.max(np.abs(C)):
            raise BuildingError("C: must be positive semidefinite")
        for name, val in (("M", M), ("C", C), ("K", K), ("Gs", Gs), ("Ls", Ls)):
            object.__setattr__(self, name, val)

    @classmethod
    def paper(cls, k_scale: float = K_SCALE, structure: StructureParams | None = None) -> Building:
        """The paper's building with the printed K multiplied by ``k_scale`` (default 1000).

        ``structure`` perturbs it (floor masses, story stiffness and damping factors); None or
        the default `StructureParams` gives the paper's matrices exactly.
        """
        if not (np.isfinite(k_scale) and k_scale > 0):
            raise BuildingError(f"k_scale: must be a finite number > 0, got {k_scale!r}")
        K = K_PRINTED * float(k_scale)
        if structure is None or structure.is_nominal:
            return cls(K=K)
        M, C, K = structure.apply(M_PRINTED, C_PRINTED, K)
        return cls(M=M, C=C, K=K)

    def state_space(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """State-space form ``q' = A q + B F + E x_g''`` with ``q = [x, x']`` (Eq 26).

        Returns
        -------
        A : ndarray, shape (6, 6)
        B : ndarray, shape (6,)
            Input vector of the structure force F (N), ``[0; M^-1 G_s]`` (Eq 4/34 sign).
        E : ndarray, shape (6,)
            Input vector of the ground acceleration (m/s^2), ``[0; -L_s]``.
        """
        Minv = np.diag(1.0 / np.diag(self.M))
        A = np.zeros((6, 6))
        A[:3, 3:] = np.eye(3)
        A[3:, :3] = -Minv @ self.K
        A[3:, 3:] = -Minv @ self.C
        B = np.concatenate([np.zeros(3), Minv @ self.Gs])
        E = np.concatenate([np.zeros(3), -self.Ls])
        return A, B, E

    def modal(self) -> tuple[np.ndarray, np.ndarray]:
        """Natural frequencies (Hz) and modal damping ratios, ascending by frequency.

        Returns
        -------
        freqs_hz : ndarray, shape (3,)
        zeta : ndarray, shape (3,)
            Damping ratios from the eigenvalues of A: ``zeta = -Re(lambda) / |lambda|``.
        """
        A, _, _ = self.state_space()
        lam = np.linalg.eigvals(A)
        lam = lam[np.imag(lam) > 0]
        lam = lam[np.argsort(np.abs(lam))]
        return np.abs(lam) / (2 * np.pi), -np.real(lam) / np.abs(lam)

    @property
    def weight(self) -> float:
        """Building weight W = (sum of floor masses) * g, in N (J5's normaliser)."""
        return float(np.trace(self.M) * G_ACCEL)

    def to_dict(self) -> dict:
        """JSON-serialisable matrices (part of a run's parameter snapshot)."""
        return {"M": self.M.tolist(), "C": self.C.tolist(), "K": self.K.tolist(),
                "Gs": self.Gs.tolist(), "Ls": self.Ls.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> Building:
        """Inverse of :meth:`to_dict`; missing keys take the paper's values."""
        unknown = set(d) - {"M", "C", "K", "Gs", "Ls"}
        if unknown:
            raise BuildingError(f"building: unknown field(s) {sorted(unknown)}")
        return cls(**d)


def story_matrices(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The story elements of a 3-DOF shear matrix: (values x_s, incidence matrices E_s).

    Story s (1..3) joins floor s-1 (the ground for s = 1) to floor s: ``x_1 = X11 + X12``,
    ``x_2 = -X12``, ``x_3 = -X23``; ``E_s`` is its contribution per unit value. The paper's K and C
    are not exactly of this form (their (2,2) entries differ from x_2 + x_3 by 0.14 % and 0.04 %):
    a perturbation adds ``(f_s - 1) x_s E_s`` to the printed matrix, so f = 1 leaves it exact.
    """
    x = np.array([X[0, 0] + X[0, 1], -X[0, 1], -X[1, 2]])
    E = np.zeros((3, 3, 3))
    E[0, 0, 0] = 1.0
    for s in (1, 2):
        a, b = s - 1, s
        E[s, a, a] = E[s, b, b] = 1.0
        E[s, a, b] = E[s, b, a] = -1.0
    return x, E


@dataclass(frozen=True)
class StructureParams:
    """Perturbations of the paper's building: floor masses and per-story stiffness/damping factors.

    Parameters
    ----------
    m1, m2, m3 : float
        Floor masses, kg (20253 each, Eq 5).
    k1, k2, k3 : float
        Factors on the stiffness of stories 1..3 (1 = the paper's): ``K = K0 + sum_s (k_s - 1) k0_s E_s``
        with ``k0_s`` and ``E_s`` from :func:`story_matrices`.
    c1, c2, c3 : float
        The same for the damping matrix C.
    """

    m1: float = 20253.0
    m2: float = 20253.0
    m3: float = 20253.0
    k1: float = 1.0
    k2: float = 1.0
    k3: float = 1.0
    c1: float = 1.0
    c2: float = 1.0
    c3: float = 1.0

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, int | float | np.floating | np.integer):
                raise BuildingError(f"structure.{f.name}: must be a number, got {v!r}")
            if not (math.isfinite(v) and v > 0):
                raise BuildingError(f"structure.{f.name}: must be finite and > 0, got {v!r}")
            object.__setattr__(self, f.name, float(v))

    @property
    def is_nominal(self) -> bool:
        """True for the paper's building (every field at its default)."""
        return self == StructureParams()

    def apply(self, M: np.ndarray, C: np.ndarray, K: np.ndarray):
        """(M, C, K) of the perturbed building, from the nominal matrices."""
        M = np.diag([self.m1, self.m2, self.m3])
        out = []
        for X, f in ((C, (self.c1, self.c2, self.c3)), (K, (self.k1, self.k2, self.k3))):
            x, E = story_matrices(X)
            Y = np.array(X, dtype=float)
            for s in range(3):
                if f[s] != 1.0:
                    Y = Y + (f[s] - 1.0) * x[s] * E[s]
            out.append(Y)
        return M, out[0], out[1]

    def to_dict(self) -> dict:
        """Plain dict."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> StructureParams:
        """Inverse of :meth:`to_dict`; unknown keys raise :class:`BuildingError`."""
        return cls(**checked_kwargs(cls, d, "structure", BuildingError))
