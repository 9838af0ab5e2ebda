"""A study spec: a base experiment (virtual rig) plus grid axes and random axes, checked.

    {"name": "...",
     "base": {experiment spec: record, scale, controller, controller_tf, law, dt, duration,
              realism, limits, rig: "virtual"},
     "grid": [{"param": "controller", "values": ["clipped-qft", "passive-on"]}, ...],
     "random": {"samples": 50, "seed": 1, "nominal": false,
                "params": [{"param": "damper.alpha_a", "dist": "uniform", "pct": 20}, ...]},
     "thresholds": {"J3": 3.0},
     "envelope_limits": {...}}

Grid parameters: ``record, scale, controller, controller_tf, dt, duration``, every ``law.*`` and
``realism.*`` field, and every field of ``damper.*``, ``actuator.*``, ``structure.*``. Random
parameters: the numeric fields of ``damper``, ``actuator`` and ``structure`` (the building's floor
masses and story stiffness/damping factors), each ``uniform`` (nominal x (1 + U(-pct, pct) %)) or
``normal`` (nominal x (1 + N(0, pct %)))). Every error is a `StudyError` naming the field.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from rt_engine.core.control.laws import CONTROLLERS, LawParams
from rt_engine.core.model.actuator import ActuatorParams
from rt_engine.core.model.building import StructureParams
from rt_engine.core.model.damper import BoucWenParams
from rt_engine.core.params import Realism
from rt_engine.core.runspec import MAX_DURATION_S, SPEC_KEYS

__all__ = ["StudyError", "StudySpec", "GridAxis", "RandomParam", "parse_study", "GRID_PARAMS",
           "RANDOM_PARAMS", "MAX_CASES", "MAX_SAMPLES", "INDEX_NAMES", "DISTRIBUTIONS"]

MAX_CASES = 20_000          # one study; the REST API and the CLI refuse more (the message says why)
MAX_SAMPLES = 20_000
MAX_VALUES = 1000           # values of one grid axis
DISTRIBUTIONS = ("uniform", "normal")
STUDY_KEYS = {"name", "base", "grid", "random", "thresholds", "envelope_limits"}
# what a case reports (rt_engine.core.study.run): indices J1-J6, tracking, envelope peaks
INDEX_NAMES = ("J1", "J2", "J3", "J4", "J5", "J6", "tracking_delay_ms", "tracking_rms_pct",
               "tracking_peak_pct", "stroke_m", "force_n", "velocity_mps", "voltage_max", "drift_m")

_BLOCKS = {"law": LawParams, "realism": Realism, "damper": BoucWenParams, "actuator": ActuatorParams,
           "structure": StructureParams}
GRID_PARAMS = (("record", "scale", "controller", "controller_tf", "dt", "duration")
               + tuple(f"{b}.{f.name}" for b, cls in _BLOCKS.items() for f in fields(cls)))
RANDOM_PARAMS = tuple(f"{b}.{f.name}" for b in ("damper", "actuator", "structure")
                      for f in fields(_BLOCKS[b]))


class StudyError(ValueError):
    """An invalid study spec; the message starts with the field (``grid[1].values: ...``)."""


@dataclass(frozen=True)
class GridAxis:
    """One grid axis: a parameter path and its values (the last axis varies fastest)."""

    param: str
    values: tuple


@dataclass(frozen=True)
class RandomParam:
    """One random axis: nominal x (1 + delta), delta ~ U(-pct, pct) % or N(0, pct %)."""

    param: str
    dist: str
    pct: float


@dataclass(frozen=True)
class StudySpec:
    """A checked study (see the module docstring); ``to_dict`` gives the normalised JSON."""

    base: dict
    grid: tuple[GridAxis, ...] = ()
    samples: int = 0
    seed: int = 0
    nominal: bool = False
    random: tuple[RandomParam, ...] = ()
    thresholds: tuple[tuple[str, float], ...] = ()
    envelope_limits: dict | None = None
    name: str = ""
    template: dict | None = None      # resolved "template of design D" (rt_engine.core.study.template)

    @property
    def n_groups(self) -> int:
        """Number of grid combinations (1 without grid axes)."""
        return math.prod(len(a.values) for a in self.grid)

    @property
    def n_samples(self) -> int:
        """Plants per grid combination: the random samples (plus the nominal one), or 1."""
        if self.template is not None:
            from rt_engine.core.study.template import n_vertices

            return n_vertices(self.template) + self.samples + (1 if self.nominal else 0)
        if not self.random:
            return 1
        return self.samples + (1 if self.nominal else 0)

    @property
    def n_cases(self) -> int:
        """Cases = grid combinations x samples."""
        return self.n_groups * self.n_samples

    def to_dict(self) -> dict:
        """The normalised spec (JSON); ``parse_study(spec.to_dict()) == spec``."""
        d: dict = {"name": self.name, "base": self.base,
                   "grid": [{"param": a.param, "values": list(a.values)} for a in self.grid]}
        if self.random or self.template is not None:
            d["random"] = {"samples": self.samples, "seed": self.seed, "nominal": self.nominal,
                           "params": [{"param": r.param, "dist": r.dist, "pct": r.pct} for r in self.random]}
            if self.template is not None:
                d["random"]["template"] = self.template
        d["thresholds"] = dict(self.thresholds)
        if self.envelope_limits is not None:
            d["envelope_limits"] = self.envelope_limits
        return d


def _int(v, name: str, lo: int, hi: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise StudyError(f"{name}: must be an integer in [{lo}, {hi}], got {v!r}")
    return v


def _finite(v, name: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise StudyError(f"{name}: must be a finite number, got {v!r}")
    return float(v)


def _base(base) -> dict:
    if not isinstance(base, dict):
        raise StudyError(f"base: must be an experiment spec (a JSON object), got {type(base).__name__}")
    unknown = set(base) - SPEC_KEYS
    if unknown:
        raise StudyError(f"base: unknown field(s) {', '.join(sorted(unknown))}")
    rig = base.get("rig", "virtual")
    if rig != "virtual":
        raise StudyError(f"base.rig: a study runs on the virtual rig only, got {rig!r}")
    if base.get("mode", "fast") != "fast":
        raise StudyError("base.mode: a study runs in fast mode (the compiled whole-run kernel)")
    if base.get("design_id") is not None:
        raise StudyError("base.design_id: resolve the design to its controller_tf first "
                         "(the backend does this when a study is posted)")
    return {k: v for k, v in base.items() if k not in ("rig", "mode", "design_id")}


def _grid(grid) -> tuple[GridAxis, ...]:
    if grid is None:
        return ()
    if not isinstance(grid, list):
        raise StudyError("grid: must be a list of {\"param\": ..., \"values\": [...]}")
    axes, seen = [], set()
    for i, ax in enumerate(grid):
        where = f"grid[{i}]"
        if not isinstance(ax, dict) or set(ax) != {"param", "values"}:
            raise StudyError(f"{where}: must be an object with exactly \"param\" and \"values\"")
        p, vals = ax["param"], ax["values"]
        if p not in GRID_PARAMS:
            raise StudyError(f"{where}.param: unknown parameter {p!r}; grid parameters are "
                             f"{', '.join(GRID_PARAMS[:6])} and the fields of law, realism, damper, "
                             "actuator, structure (e.g. law.sc)")
        if p in seen:
            raise StudyError(f"{where}.param: {p!r} appears twice")
        seen.add(p)
        if not isinstance(vals, list) or not 1 <= len(vals) <= MAX_VALUES:
            raise StudyError(f"{where}.values: must be a list of 1..{MAX_VALUES} values")
        for j, v in enumerate(vals):
            _grid_value(p, v, f"{where}.values[{j}]")
        axes.append(GridAxis(p, tuple(vals)))
    return tuple(axes)


def _grid_value(p: str, v, where: str) -> None:
    """Type checks of one grid value; the core's own checks run when the cases are built."""
    if p == "record":
        if not isinstance(v, str) or not 0 < len(v) <= 200:
            raise StudyError(f"{where}: a record name (1..200 characters), got {v!r}")
    elif p == "controller":
        if v not in CONTROLLERS:
            raise StudyError(f"{where}: unknown controller {v!r}; choose from {', '.join(CONTROLLERS)}")
    elif p == "controller_tf":
        if v is not None and not isinstance(v, dict):
            raise StudyError(f"{where}: a controller {{gain, zeros, poles}} or null, got {v!r}")
    elif p == "duration":
        if v is not None and not (0 < _finite(v, where) <= MAX_DURATION_S):
            raise StudyError(f"{where}: must be in (0, {MAX_DURATION_S:g}] s or null, got {v!r}")
    elif p in ("law.coupling",):
        if not isinstance(v, bool):
            raise StudyError(f"{where}: must be true or false, got {v!r}")
    elif p == "realism.adc_bits":
        if v is not None:
            _int(v, where, 2, 32)
    elif p in ("realism.extra_delay_steps", "realism.seed", "law.feedback_sign"):
        if isinstance(v, bool) or not isinstance(v, int):
            raise StudyError(f"{where}: must be an integer, got {v!r}")
    else:
        _finite(v, where)


def _random(r) -> tuple[int, int, bool, tuple[RandomParam, ...], dict | None]:
    if r is None:
        return 0, 0, False, (), None
    if not isinstance(r, dict):
        raise StudyError("random: must be {\"samples\": N, \"seed\": S, \"params\": [...]}")
    unknown = set(r) - {"samples", "seed", "nominal", "params", "template"}
    if unknown:
        raise StudyError(f"random: unknown field(s) {', '.join(sorted(unknown))}")
    template = None
    if r.get("template") is not None:
        from rt_engine.core.study.template import parse_template

        template = parse_template(r["template"])
    samples = _int(r.get("samples", 0 if template else None), "random.samples",
                   0 if template else 1, MAX_SAMPLES)
    seed = _int(r.get("seed", 0), "random.seed", 0, 2**63 - 1)
    nominal = r.get("nominal", False)
    if not isinstance(nominal, bool):
        raise StudyError(f"random.nominal: must be true or false, got {nominal!r}")
    params = r.get("params", [] if template else None)
    if not isinstance(params, list) or not (params or template):
        raise StudyError("random.params: must be a non-empty list of {\"param\", \"dist\", \"pct\"}")
    out, seen = [], {p["to"] for p in template["params"]} if template else set()
    for i, p in enumerate(params):
        where = f"random.params[{i}]"
        if not isinstance(p, dict) or set(p) != {"param", "dist", "pct"}:
            raise StudyError(f"{where}: must be an object with exactly \"param\", \"dist\" and \"pct\"")
        if p["param"] not in RANDOM_PARAMS:
            raise StudyError(f"{where}.param: {p['param']!r} cannot be sampled; random parameters are the "
                             "fields of damper, actuator and structure (e.g. damper.alpha_a, structure.k1)")
        if p["param"] in seen:
            raise StudyError(f"{where}.param: {p['param']!r} appears twice (or is sampled by the template)")
        seen.add(p["param"])
        if p["dist"] not in DISTRIBUTIONS:
            raise StudyError(f"{where}.dist: must be one of {', '.join(DISTRIBUTIONS)}, got {p['dist']!r}")
        pct = _finite(p["pct"], f"{where}.pct")
        if not 0 < pct <= 100:
            raise StudyError(f"{where}.pct: must be in (0, 100] %, got {pct!r}")
        out.append(RandomParam(p["param"], p["dist"], pct))
    return samples, seed, nominal, tuple(out), template


def _thresholds(t) -> tuple[tuple[str, float], ...]:
    if t is None:
        return ()
    if not isinstance(t, dict):
        raise StudyError("thresholds: must be an object {index: value}, e.g. {\"J3\": 3.0}")
    out = []
    for k, v in t.items():
        if k not in INDEX_NAMES:
            raise StudyError(f"thresholds.{k}: unknown index; choose from {', '.join(INDEX_NAMES)}")
        out.append((k, _finite(v, f"thresholds.{k}")))
    return tuple(out)


def parse_study(d) -> StudySpec:
    """Check a study spec (JSON object) and return it as a `StudySpec`.

    Parameters
    ----------
    d : dict
        See the module docstring.

    Returns
    -------
    StudySpec

    Raises
    ------
    StudyError
        Naming the field; also when the study has more than :data:`MAX_CASES` cases.
    """
    if isinstance(d, StudySpec):
        return d
    if not isinstance(d, dict):
        raise StudyError(f"study: must be a JSON object, got {type(d).__name__}")
    unknown = set(d) - STUDY_KEYS
    if unknown:
        raise StudyError(f"study: unknown field(s) {', '.join(sorted(unknown))}")
    if "base" not in d:
        raise StudyError("base: required (the experiment spec every case starts from)")
    name = d.get("name", "")
    if not isinstance(name, str) or len(name) > 200:
        raise StudyError("name: must be a string of at most 200 characters")
    lim = d.get("envelope_limits")
    if lim is not None and not isinstance(lim, dict):
        raise StudyError("envelope_limits: must be an object of limits")
    samples, seed, nominal, rnd, template = _random(d.get("random"))
    spec = StudySpec(base=_base(d["base"]), grid=_grid(d.get("grid")), samples=samples, seed=seed,
                     nominal=nominal, random=rnd, thresholds=_thresholds(d.get("thresholds")),
                     envelope_limits=lim, name=name, template=template)
    if spec.n_cases > MAX_CASES:
        sizes = " x ".join(str(len(a.values)) for a in spec.grid) or "1"
        raise StudyError(f"study: {spec.n_cases} cases (grid {sizes} x {spec.n_samples} samples) is more "
                         f"than the {MAX_CASES} one study may have; split it or use fewer samples")
    return spec
