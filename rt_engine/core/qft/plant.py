"""Uncertain plants and their templates on the Nichols plane.

A plant is ``P(s) = num(s; q) / den(s; q)`` whose polynomial coefficients are functions of
uncertain parameters ``q``: intervals (gridded with both edges always included) and discrete
sets. Everything is vectorised over the flattened parameter grid: a coefficient is an array
with one entry per template point. A frequency-response-data (FRD) template of measured
complex points is also accepted.
"""

from __future__ import annotations

import ast
import itertools
import operator
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "DesignError", "UncertainParameter", "UncertainPlant", "FrdPlant",
    "parse_expression", "polyval_batch", "nichols",
]


class DesignError(ValueError):
    """A bad QFT design input; the message names the field and the reason."""


# ------------------------------------------------------------------ safe coefficient expressions
_BINOPS = {ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul,
           ast.Div: operator.truediv, ast.Pow: operator.pow}
_UNOPS = {ast.USub: operator.neg, ast.UAdd: operator.pos}


def parse_expression(text: str | float, field_name: str) -> Callable[[Mapping[str, np.ndarray]], np.ndarray]:
    """Compile an arithmetic coefficient expression (numbers, names, + - * / **, parentheses).

    Parameters
    ----------
    text : str or float
        The expression, e.g. ``"c11 + a1*S_F/S_L"``; a number is a constant.
    field_name : str
        Used in error messages.

    Returns
    -------
    callable
        ``f(values) -> array`` evaluating the expression on a mapping of parameter arrays.
    """
    if isinstance(text, bool):
        raise DesignError(f"{field_name}: expected a number or an expression, got {text!r}")
    if isinstance(text, int | float):
        val = float(text)
        if not np.isfinite(val):
            raise DesignError(f"{field_name}: coefficient must be finite")
        return lambda values: np.asarray(val)
    if not isinstance(text, str) or not text.strip():
        raise DesignError(f"{field_name}: expected a number or an expression, got {text!r}")
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError as exc:
        raise DesignError(f"{field_name}: cannot parse expression {text!r} ({exc.msg})") from None

    def check(node):
        if isinstance(node, ast.Expression):
            return check(node.body)
        if isinstance(node, ast.BinOp) and type(node.op) in _BINOPS:
            return check(node.left) | check(node.right)
        if isinstance(node, ast.UnaryOp) and type(node.op) in _UNOPS:
            return check(node.operand)
        if isinstance(node, ast.Constant) and isinstance(node.value, int | float) \
                and not isinstance(node.value, bool):
            return set()
        if isinstance(node, ast.Name):
            return {node.id}
        raise DesignError(f"{field_name}: unsupported syntax in expression {text!r}")

    names = check(tree)

    def ev(node, values):
        if isinstance(node, ast.Expression):
            return ev(node.body, values)
        if isinstance(node, ast.BinOp):
            return _BINOPS[type(node.op)](ev(node.left, values), ev(node.right, values))
        if isinstance(node, ast.UnaryOp):
            return _UNOPS[type(node.op)](ev(node.operand, values))
        if isinstance(node, ast.Constant):
            return float(node.value)
        return values[node.id]

    def f(values):
        missing = names - set(values)
        if missing:
            raise DesignError(f"{field_name}: unknown parameter {sorted(missing)[0]!r} in {text!r}")
        with np.errstate(all="ignore"):
            return np.asarray(ev(tree, values), dtype=float)

    f.names = names  # type: ignore[attr-defined]
    return f


# ------------------------------------------------------------------ parameters
@dataclass(frozen=True)
class UncertainParameter:
    """One uncertain parameter: an interval [lo, hi] or a discrete set of values.

    Parameters
    ----------
    name : str
        Parameter name used in coefficient expressions.
    values : sequence of float
        The grid values (for an interval, built by :meth:`interval`: ``n`` points, both edges
        included, log-spaced when the interval spans a decade or more).
    kind : str
        ``"interval"``, ``"discrete"`` or ``"fixed"``.
    lo, hi : float
        Interval ends (for a discrete set: its smallest and largest value).
    spacing : str
        ``"linear"`` or ``"log"``: how the interval is sampled (grid and exact templates alike).
    """

    name: str
    values: tuple[float, ...]
    kind: str = "discrete"
    lo: float = 0.0
    hi: float = 0.0
    spacing: str = "linear"

    @classmethod
    def interval(cls, name: str, lo: float, hi: float, n: int = 5,
                 spacing: str = "auto") -> UncertainParameter:
        """An interval [lo, hi] gridded with n points, both edges included.

        ``spacing="auto"`` samples logarithmically when ``lo > 0`` and ``hi/lo ≥ 10`` (a parameter
        spanning decades: linear points would leave its lower decade almost empty).
        """
        lo, hi = float(lo), float(hi)
        if not (np.isfinite(lo) and np.isfinite(hi)) or hi < lo:
            raise DesignError(f"params.{name}.interval: need finite lo <= hi, got [{lo}, {hi}]")
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise DesignError(f"params.{name}.n: must be an integer >= 1, got {n!r}")
        if spacing not in ("auto", "linear", "log"):
            raise DesignError(f"params.{name}.spacing: must be 'auto', 'linear' or 'log', got {spacing!r}")
        if spacing == "log" and not (lo > 0 or hi < 0):
            raise DesignError(f"params.{name}.spacing: 'log' needs an interval of one sign without 0")
        if spacing == "auto":
            spacing = "log" if (lo > 0 and hi / lo >= 10) or (hi < 0 and lo / hi >= 10) else "linear"
        if hi == lo:
            return cls(name, (lo,), "fixed", lo, hi, "linear")
        n = max(n, 2)
        p = cls(name, (), "interval", lo, hi, spacing)
        return cls(name, tuple(p.at(np.linspace(0.0, 1.0, n)).tolist()), "interval", lo, hi, spacing)

    @classmethod
    def discrete(cls, name: str, values: Sequence[float]) -> UncertainParameter:
        """A discrete set of values."""
        vals = tuple(float(v) for v in values)
        if not vals or not all(np.isfinite(vals)):
            raise DesignError(f"params.{name}.values: need a non-empty list of finite numbers")
        return cls(name, vals, "discrete" if len(vals) > 1 else "fixed", min(vals), max(vals))

    def at(self, u) -> np.ndarray:
        """Parameter values at unit coordinates ``u`` ∈ [0, 1] along the interval (its spacing)."""
        u = np.asarray(u, dtype=float)
        if self.spacing == "log":
            return self.lo * (self.hi / self.lo) ** u
        return self.lo + (self.hi - self.lo) * u

    @property
    def centre(self) -> float:
        """The default nominal value: interval centre, or the first discrete value."""
        if self.kind == "interval":
            return 0.5 * (self.lo + self.hi)
        return self.values[0]


def polyval_batch(coeffs: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Evaluate many polynomials at many points (Horner).

    Parameters
    ----------
    coeffs : ndarray, shape (n_coef, N)
        Coefficients, highest power first, one column per polynomial.
    s : ndarray, shape (F,)
        Complex evaluation points.

    Returns
    -------
    ndarray, shape (F, N)
    """
    s = np.asarray(s, dtype=complex)[:, None]
    out = np.zeros((s.shape[0], coeffs.shape[1]), dtype=complex)
    for c in coeffs:
        out = out * s + c[None, :]
    return out


def nichols(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Phase (deg, in (-360, 0]) and magnitude (dB) of complex values."""
    ph = np.degrees(np.angle(values))
    ph = np.where(ph > 0, ph - 360.0, ph)
    with np.errstate(divide="ignore"):
        mag = 20.0 * np.log10(np.abs(values))
    return ph, mag


# ------------------------------------------------------------------ plants
@dataclass
class UncertainPlant:
    """A transfer function with coefficient expressions over uncertain parameters.

    Parameters
    ----------
    num, den : sequence of str or float
        Coefficient expressions, highest power of s first.
    params : sequence of UncertainParameter
        The uncertain (and fixed) parameters.
    nominal : mapping, optional
        Parameter values of the nominal plant (default: interval centres, first discrete value).
        The nominal plant need not be a template point.
    """

    num: Sequence[str | float]
    den: Sequence[str | float]
    params: Sequence[UncertainParameter]
    nominal: Mapping[str, float] | None = None
    points: Mapping[str, np.ndarray] | None = None
    _num_f: list = field(init=False, repr=False)
    _den_f: list = field(init=False, repr=False)

    def __post_init__(self):
        if not isinstance(self.num, list | tuple) or not self.num:
            raise DesignError("plant.num: need a non-empty list of coefficients")
        if not isinstance(self.den, list | tuple) or not self.den:
            raise DesignError("plant.den: need a non-empty list of coefficients")
        self._num_f = [parse_expression(c, f"plant.num[{i}]") for i, c in enumerate(self.num)]
        self._den_f = [parse_expression(c, f"plant.den[{i}]") for i, c in enumerate(self.den)]
        names = [p.name for p in self.params]
        if len(set(names)) != len(names):
            raise DesignError("params: duplicate parameter names")
        nominal = dict(self.nominal or {})
        for k in nominal:
            if k not in names:
                raise DesignError(f"nominal.{k}: not a parameter of the plant")
        self.nominal = {p.name: float(nominal.get(p.name, p.centre)) for p in self.params}
        nom = {k: np.array([v]) for k, v in self.nominal.items()}
        num_nom, den_nom = self.coeffs_at(nom)
        self.num_nominal = _trim_common(num_nom)
        self.den_nominal = _trim_common(den_nom)
        self.set_points(self.points)

    def set_points(self, points: Mapping[str, np.ndarray] | None) -> None:
        """Use these parameter points as the template (None: the Cartesian grid of the params)."""
        self.points = None if points is None else {k: np.asarray(v, dtype=float) for k, v in points.items()}
        grid = self.grid()
        num, den = self.coeffs_at(grid)
        if not np.all(np.isfinite(num)) or not np.all(np.isfinite(den)):
            raise DesignError("plant: coefficients are not finite on the parameter grid")
        if np.any(np.all(den == 0, axis=0)):
            raise DesignError("plant.den: denominator is identically zero for some parameter values")
        self.num_coeffs = _trim_common(num)
        self.den_coeffs = _trim_common(den)
        if self.num_coeffs.shape[0] > self.den_coeffs.shape[0]:
            raise DesignError("plant: improper (numerator degree above denominator degree)")

    def coeffs_at(self, values: Mapping[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """Numerator and denominator coefficients, shape (n_coef, M), at M parameter points."""
        n_pts = len(next(iter(values.values()))) if values else 1
        return self._coeffs(self._num_f, values, n_pts), self._coeffs(self._den_f, values, n_pts)

    def response_at(self, values: Mapping[str, np.ndarray], omega: np.ndarray) -> np.ndarray:
        """P(jω) at M parameter points, shape (len(omega), M)."""
        num, den = self.coeffs_at(values)
        s = 1j * np.asarray(omega, dtype=float)
        with np.errstate(all="ignore"):
            return polyval_batch(num, s) / polyval_batch(den, s)

    def grid(self) -> dict[str, np.ndarray]:
        """The template's parameter points: name -> array of length n_points.

        The points set by :meth:`set_points` (an exact template), else the Cartesian grid of the
        parameters' values.
        """
        if self.points is not None:
            return dict(self.points)
        combos = list(itertools.product(*[p.values for p in self.params]))
        return {p.name: np.array([c[i] for c in combos], dtype=float) for i, p in enumerate(self.params)}

    @staticmethod
    def _coeffs(funcs, values, n_pts) -> np.ndarray:
        return np.stack([np.broadcast_to(f(values), (n_pts,)).astype(float) for f in funcs])

    @property
    def n_points(self) -> int:
        """Number of template points (parameter combinations)."""
        return self.num_coeffs.shape[1]

    def response(self, omega: np.ndarray) -> np.ndarray:
        """Template responses P(jω) at every parameter point, shape (len(omega), n_points)."""
        s = 1j * np.asarray(omega, dtype=float)
        with np.errstate(all="ignore"):
            return polyval_batch(self.num_coeffs, s) / polyval_batch(self.den_coeffs, s)

    def nominal_response(self, omega: np.ndarray) -> np.ndarray:
        """The nominal plant P0(jω), shape (len(omega),)."""
        s = 1j * np.asarray(omega, dtype=float)
        with np.errstate(all="ignore"):
            return (polyval_batch(self.num_nominal, s) / polyval_batch(self.den_nominal, s))[:, 0]

    @property
    def has_polynomials(self) -> bool:
        """True: closed-loop poles can be computed from the coefficients."""
        return True


def _trim_common(c: np.ndarray) -> np.ndarray:
    """Drop leading rows that are zero for every parameter point."""
    k = 0
    while k < c.shape[0] - 1 and np.all(c[k] == 0):
        k += 1
    return c[k:]


@dataclass
class FrdPlant:
    """A frequency-response-data template: measured complex points at each frequency.

    Parameters
    ----------
    omega : ndarray, shape (F,)
        Frequencies in rad/s.
    points : ndarray, shape (F, N)
        Complex plant responses (N template points per frequency).
    nominal : ndarray, shape (F,)
        The nominal response at each frequency.
    """

    omega: np.ndarray
    points: np.ndarray
    nominal: np.ndarray

    def __post_init__(self):
        self.omega = np.asarray(self.omega, dtype=float)
        self.points = np.asarray(self.points, dtype=complex)
        self.nominal = np.asarray(self.nominal, dtype=complex)
        if self.points.ndim != 2 or self.points.shape[1] == 0 or self.points.shape[0] != self.omega.size:
            raise DesignError("frd.points: need one non-empty list of points per frequency")
        if self.nominal.shape != self.omega.shape:
            raise DesignError("frd.nominal: need one point per frequency")
        if np.any(self.points == 0) or not np.all(np.isfinite(self.points)):
            raise DesignError("frd.points: points must be finite and non-zero")

    @property
    def n_points(self) -> int:
        """Number of template points per frequency."""
        return self.points.shape[1]

    def _index(self, omega):
        omega = np.asarray(omega, dtype=float)
        idx = np.array([int(np.argmin(np.abs(self.omega - w))) for w in omega.ravel()], dtype=int)
        if omega.size and not np.allclose(self.omega[idx], omega, rtol=1e-9):
            raise DesignError("frequencies_hz: an FRD plant is only known at its measured frequencies")
        return idx

    def response(self, omega: np.ndarray) -> np.ndarray:
        """Measured template points at the given (measured) frequencies."""
        return self.points[self._index(omega)]

    def nominal_response(self, omega: np.ndarray) -> np.ndarray:
        """Measured nominal response at the given (measured) frequencies."""
        return self.nominal[self._index(omega)]

    @property
    def has_polynomials(self) -> bool:
        """False: no closed-loop pole check is possible for measured data."""
        return False
