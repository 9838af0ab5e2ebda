"""Every named parameter of a simulation, with MODEL.md's defaults, checked on construction.

``SimulationParams.to_dict()`` is the run's parameter snapshot (JSON-serialisable) and
``from_dict`` its inverse; ``snapshot()`` adds the derived model matrices.
"""

from __future__ import annotations

import functools
import math
from dataclasses import asdict, dataclass, field, fields

import numpy as np

from rt_engine.core.control.controllers import DISCRETISATION_METHODS, ControllerTF, paper_controller
from rt_engine.core.control.laws import CONTROLLERS, LawParams
from rt_engine.core.errors import FieldError
from rt_engine.core.model.actuator import ActuatorParams, state_space_blocks
from rt_engine.core.model.building import K_SCALE, Building, StructureParams
from rt_engine.core.model.damper import S_F_DEFAULT, S_L_DEFAULT, BoucWenParams
from rt_engine.core.model.fields import checked_kwargs

__all__ = [
    "ParamsError", "Realism", "SimulationParams", "LawParams", "INTEGRATORS", "rk4_step_limit",
    "linear_eigenvalues",
]

INTEGRATORS = ("rk4",)


class ParamsError(FieldError):
    """A simulation parameter is invalid; ``loc`` names the field, the message the reason."""


def _number(v, loc: tuple, *, positive: bool = False, nonneg: bool = False, hi: float = math.inf) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
        raise ParamsError(loc, f"must be a number, got {v!r}")
    v = float(v)
    if not math.isfinite(v):
        raise ParamsError(loc, f"must be finite, got {v!r}")
    if positive and v <= 0:
        raise ParamsError(loc, f"must be > 0, got {v!r}")
    if nonneg and v < 0:
        raise ParamsError(loc, f"must be >= 0, got {v!r}")
    if v > hi:
        raise ParamsError(loc, f"must be <= {hi:g}, got {v!r}")
    return v


def _int(v, loc: tuple, lo: int, hi: int) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not lo <= v <= hi:
        raise ParamsError(loc, f"must be an integer in [{lo}, {hi}], got {v!r}")
    return int(v)


@dataclass(frozen=True)
class Realism:
    """Measurement imperfections applied inside the step (so fast and paced runs agree).

    Parameters
    ----------
    lvdt_noise_m : float
        Std of white Gaussian noise on the LVDT (measured piston displacement), m (at most 1).
    loadcell_noise_n : float
        Std of white Gaussian noise on the load cell (damper force), N (at most 1e6). The measured
        force is what the law uses and what drives the structure (held through the step).
    adc_bits : int or None
        A/D resolution over ``+-lvdt_range_m`` and ``+-loadcell_range_n``; None = ideal.
    extra_delay_steps : int
        Extra transport delay of the commands to the rig (piston displacement, voltage), steps.
    seed : int
        Seed of the counter-based noise generator (noise of step k depends on (seed, k) only).
    lvdt_range_m, loadcell_range_n : float
        Full-scale ranges of the two A/D channels (half the 25.4 mm stroke; 3000 N).
    """

    lvdt_noise_m: float = 0.0
    loadcell_noise_n: float = 0.0
    adc_bits: int | None = None
    extra_delay_steps: int = 0
    seed: int = 0
    lvdt_range_m: float = 0.0127
    loadcell_range_n: float = 3000.0

    def __post_init__(self):
        object.__setattr__(self, "lvdt_noise_m",
                           _number(self.lvdt_noise_m, ("realism", "lvdt_noise_m"), nonneg=True, hi=1.0))
        object.__setattr__(self, "loadcell_noise_n",
                           _number(self.loadcell_noise_n, ("realism", "loadcell_noise_n"), nonneg=True,
                                   hi=1e6))
        if self.adc_bits is not None:
            object.__setattr__(self, "adc_bits", _int(self.adc_bits, ("realism", "adc_bits"), 2, 32))
        object.__setattr__(self, "extra_delay_steps",
                           _int(self.extra_delay_steps, ("realism", "extra_delay_steps"), 0, 10000))
        object.__setattr__(self, "seed", _int(self.seed, ("realism", "seed"), 0, 2**63 - 1))
        for name in ("lvdt_range_m", "loadcell_range_n"):
            object.__setattr__(self, name, _number(getattr(self, name), ("realism", name), positive=True))

    @property
    def active(self) -> bool:
        """True if any imperfection is switched on."""
        return bool(self.lvdt_noise_m or self.loadcell_noise_n or self.adc_bits or self.extra_delay_steps)

    def to_dict(self) -> dict:
        """Plain dict."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> Realism:
        """Inverse of :meth:`to_dict`."""
        return cls(**checked_kwargs(cls, d, "realism", ParamsError))


def _rk4_amp(z: complex) -> float:
    return abs(1 + z + z * z / 2 + z ** 3 / 6 + z ** 4 / 24)


def _first_unstable(grid: np.ndarray, lam: complex) -> int | None:
    """Index of the first step in ``grid`` with ``|R(h lam)| > 1 + 1e-12``, as the scalar
    ``_rk4_amp`` decides it: the scan is vectorised, and every point numpy puts within 1e-9 of the
    threshold (where array rounding could differ from the scalar arithmetic) is decided by
    ``_rk4_amp`` itself."""
    z = grid * lam
    amp = np.abs(1 + z * (1 + z * (0.5 + z * (1 / 6 + z / 24))))   # Horner: no complex powers
    thr = 1.0 + 1e-12
    bad = amp > thr
    for j in np.flatnonzero(np.abs(amp - thr) < 1e-9):
        bad[j] = _rk4_amp(grid[j] * lam) > thr
    idx = np.flatnonzero(bad)
    if not idx.size:
        return None
    i = int(idx[0])
    while not _rk4_amp(grid[i] * lam) > thr:   # array and scalar disagree far from the threshold: never
        rest = np.flatnonzero(bad[i + 1:])        # seen, but the scalar's verdict is the definition
        if not rest.size:
            return None
        i += 1 + int(rest[0])
    return i


def rk4_step_limit(eigenvalues) -> float:
    """Largest step for which classical RK4 is stable on every given (stable) eigenvalue.

    For each eigenvalue ``lam`` the first ``h`` with ``|R(h lam)| > 1`` is found by a scan and a
    bisection, ``R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24``; the minimum over eigenvalues is returned.

    Parameters
    ----------
    eigenvalues : array_like of complex

    Returns
    -------
    float
        Step limit in s (inf if there is no nonzero eigenvalue).
    """
    limit = math.inf
    for lam in np.asarray(eigenvalues, complex):
        limit = min(limit, _eigenvalue_limit(lam))
    return limit


@functools.lru_cache(maxsize=4096)   # a study checks the same blocks' eigenvalues thousands of times
def _eigenvalue_limit(lam: np.complex128) -> float:
    if abs(lam) == 0 or lam.real >= 0:
        return math.inf
    grid = np.linspace(1e-3, 3.0, 3000) / abs(lam)
    i = _first_unstable(grid, lam)
    if i is None:
        return math.inf
    hi = grid[i]
    lo = grid[max(0, np.searchsorted(grid, hi) - 1)]
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _rk4_amp(mid * lam) <= 1.0 + 1e-12 else (lo, mid)
    return float(lo)


def linear_eigenvalues(building: Building, actuator: ActuatorParams, damper: BoucWenParams) -> np.ndarray:
    """Eigenvalues of the linear blocks integrated by RK4: building, G_ff, G_xu, G_t and Eq 11."""
    A, _, _ = building.state_space()
    As, _, _, _ = state_space_blocks(actuator)
    return np.concatenate([np.linalg.eigvals(A), *[np.linalg.eigvals(a) for a in As],
                           [-1.0 / actuator.tau_t, -damper.eta]])


@functools.lru_cache(maxsize=64)
def _dt_limit(k_scale: float, actuator: ActuatorParams, eta: float) -> float:
    # a scan in Python (~2 ms): every checked spec needs it, nearly always for the same model.
    # Keyed by the damper's eta only -- the one damper parameter in the linear blocks (Eq 11) --
    # so a study varying the Bouc-Wen parameters does not rescan for every case.
    return rk4_step_limit(linear_eigenvalues(Building.paper(k_scale), actuator, BoucWenParams(eta=eta)))


@dataclass(frozen=True)
class SimulationParams:
    """All parameters of one simulated or hybrid run (defaults as in MODEL.md).

    Parameters
    ----------
    dt : float
        Loop step Ts in s (5e-4); must be below the RK4 stability limit of the linear blocks.
    controller : str
        One of ``uncontrolled, passive-off, passive-on, clipped-qft, model-qft``.
    scale : float
        Ground-motion amplitude scale (0.4), recorded with the run.
    law : LawParams
    controller_tf : ControllerTF or None
        Overrides the paper's controller (Eq 39 for clipped-qft, Eq 50 for model-qft).
    discretisation : str
        How the controller becomes a discrete block: ``tustin`` (default), ``zoh``, ``foh``,
        ``backward``.
    damper : BoucWenParams
    actuator : ActuatorParams
    realism : Realism
    integrator : str
        ``rk4`` (fixed-step classical Runge-Kutta).
    structure : StructureParams
        Floor masses and story stiffness/damping factors of the building (default: the paper's).
    s_l, s_f : float
        Displacement (7.25) and force (60) scale factors between structure and damper.
    k_scale : float
        Factor on the printed stiffness matrix (1000: printed kN/m -> N/m).
    """

    dt: float = 5e-4
    controller: str = "clipped-qft"
    scale: float = 0.4
    law: LawParams = field(default_factory=LawParams)
    controller_tf: ControllerTF | None = None
    discretisation: str = "tustin"
    damper: BoucWenParams = field(default_factory=BoucWenParams)
    actuator: ActuatorParams = field(default_factory=ActuatorParams)
    realism: Realism = field(default_factory=Realism)
    structure: StructureParams = field(default_factory=StructureParams)
    integrator: str = "rk4"
    s_l: float = S_L_DEFAULT
    s_f: float = S_F_DEFAULT
    k_scale: float = K_SCALE

    def __post_init__(self):
        dt = _number(self.dt, ("dt",), positive=True)
        object.__setattr__(self, "dt", dt)
        if self.controller not in CONTROLLERS:
            raise ParamsError(("controller",),
                              f"unknown {self.controller!r}; choose from {list(CONTROLLERS)}")
        for name in ("scale", "s_l", "s_f", "k_scale"):
            object.__setattr__(self, name, _number(getattr(self, name), (name,), positive=True))
        for name, cls in (("law", LawParams), ("damper", BoucWenParams), ("actuator", ActuatorParams),
                          ("realism", Realism), ("structure", StructureParams)):
            v = getattr(self, name)
            if isinstance(v, dict):
                v = cls.from_dict(v)
                object.__setattr__(self, name, v)
            if not isinstance(v, cls):
                raise ParamsError((name,), f"must be a {cls.__name__}, got {type(v).__name__}")
        if isinstance(self.controller_tf, dict):
            object.__setattr__(self, "controller_tf", ControllerTF.from_dict(self.controller_tf))
        if self.controller_tf is not None and not isinstance(self.controller_tf, ControllerTF):
            raise ParamsError(("controller_tf",), "must be {gain, zeros, poles} or null")
        if self.discretisation not in DISCRETISATION_METHODS:
            raise ParamsError(("discretisation",), f"unknown {self.discretisation!r}; "
                              f"choose from {sorted(DISCRETISATION_METHODS)}")
        if self.integrator not in INTEGRATORS:
            raise ParamsError(("integrator",),
                              f"unknown {self.integrator!r}; choose from {list(INTEGRATORS)}")
        limit = self.dt_limit()
        if dt >= limit:
            raise ParamsError(("dt",), f"{dt:g} s is above the RK4 stability limit {limit:.6g} s of the "
                              f"linear blocks (fastest |eigenvalue| {self._fastest():.0f} rad/s); "
                              f"use dt < {limit:.6g}")

    # --- derived -----------------------------------------------------------------------
    def building(self) -> Building:
        """The building with this ``k_scale`` and ``structure``."""
        return Building.paper(self.k_scale, self.structure)

    def _fastest(self) -> float:
        return float(np.max(np.abs(linear_eigenvalues(self.building(), self.actuator, self.damper))))

    def dt_limit(self) -> float:
        """RK4 stability limit (s) from the eigenvalues of the linear blocks."""
        return _dt_limit(self.k_scale, self.actuator, self.damper.eta)

    def effective_controller(self) -> ControllerTF | None:
        """The controller the law uses: the override, else the paper's; None for baselines."""
        if self.controller in ("clipped-qft", "model-qft"):
            return self.controller_tf or paper_controller(self.controller)
        return None

    def passive_voltage(self) -> float:
        """Constant voltage of the passive baselines (0 V or law.vmax)."""
        return self.law.vmax if self.controller == "passive-on" else 0.0

    # --- serialisation -------------------------------------------------------------------
    def to_dict(self) -> dict:
        """JSON-serialisable dict of every parameter (inverse: :meth:`from_dict`)."""
        return {
            "dt": self.dt, "controller": self.controller, "scale": self.scale, "law": self.law.to_dict(),
            "controller_tf": None if self.controller_tf is None else self.controller_tf.to_dict(),
            "discretisation": self.discretisation, "damper": self.damper.to_dict(),
            "actuator": self.actuator.to_dict(), "realism": self.realism.to_dict(),
            "structure": self.structure.to_dict(), "integrator": self.integrator, "s_l": self.s_l,
            "s_f": self.s_f, "k_scale": self.k_scale,
        }

    @classmethod
    def from_dict(cls, d: dict) -> SimulationParams:
        """Build from a (partial) dict; unknown keys raise :class:`ParamsError`."""
        if not isinstance(d, dict):
            raise ParamsError(("params",), f"must be an object, got {type(d).__name__}")
        unknown = set(d) - {f.name for f in fields(cls)}
        if unknown:
            raise ParamsError(("params",), f"unknown field(s) {sorted(unknown)}")
        return cls(**d)

    def replace(self, **changes) -> SimulationParams:
        """A copy with some fields changed (checked again)."""
        d = {f.name: getattr(self, f.name) for f in fields(self)}
        d.update(changes)
        return SimulationParams(**d)

    def snapshot(self) -> dict:
        """``to_dict()`` plus the derived model: matrices, blocks, controller, limits."""
        b = self.building()
        A, B, E = b.state_space()
        freqs, zeta = b.modal()
        As, Bs, Cs, Ds = state_space_blocks(self.actuator)
        ctrl = self.effective_controller()
        snap = self.to_dict()
        snap["model"] = {
            "building": b.to_dict(), "A": A.tolist(), "B_force": B.tolist(), "E_ground": E.tolist(),
            "modal_freqs_hz": freqs.tolist(), "modal_damping": zeta.tolist(), "weight_n": b.weight,
            "blocks": {"order": ["ff_V0", "ff_Vmax", "xu_V0", "xu_Vmax"], "A": As.tolist(),
                       "B": Bs.tolist(), "C": Cs.tolist(), "D": Ds.tolist()},
            "dt_limit_s": self.dt_limit(),
        }
        if ctrl is not None:
            dc = ctrl.discretise(self.dt, self.discretisation)
            snap["model"]["controller"] = {"tf": ctrl.to_dict(), "Ad": dc.Ad.tolist(), "Bd": dc.Bd.tolist(),
                                           "Cd": dc.Cd.tolist(), "Dd": dc.Dd, "method": dc.method}
        return snap
