"""The run spec (docs/contracts.md section 2): its fields, defaults, bounds and checks, in one place.

The engine prepares a run from it (`rt_engine.core.spec.prepare_run`), the web API's request
schema delegates every spec field to it (adding only what the web alone has: uploads, designs,
batches, names), and the browser reads its choices and bounds from ``GET /api/v1/meta``.

``RunSpec.from_dict(d)`` checks a JSON object and returns the spec with every default filled;
``to_dict()`` is the stored/claimed JSON form. Any problem raises `SpecError`: ``loc`` names
the field as data (``("limits", "stroke_m")``), ``errors`` lists every problem found.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields

import numpy as np

from rt_engine.core.channels import N_CHANNELS
from rt_engine.core.control.controllers import ControllerTF
from rt_engine.core.control.laws import CONTROLLERS, LawParams
from rt_engine.core.errors import FieldError
from rt_engine.core.model.ground_motion import DEFAULT_RECORD, DEFAULT_SCALE
from rt_engine.core.params import Realism, SimulationParams
from rt_engine.core.safety import Limits

__all__ = ["RunSpec", "SpecError", "MODES", "SPEC_KEYS", "LAW_KEYS", "REALISM_KEYS", "QFT_CONTROLLERS",
           "MAX_DURATION_S", "MAX_DT", "MAX_SCALE", "MAX_TF_ROOTS", "MAX_NAME_LENGTH", "MAX_DESIGN_ID",
           "MAX_STEPS", "MAX_SIGNAL_BYTES", "check_size"]

MODES = ("fast", "realtime")
QFT_CONTROLLERS = ("clipped-qft", "model-qft")   # the laws that take a controller_tf
MAX_DURATION_S = 600.0     # the engine's longest run
MAX_DT = 1e-2              # a coarse bound; the RK4 stability limit (~8.9e-4 s, MODEL.md) is checked too
MAX_SCALE = 100.0
MAX_TF_ROOTS = 50          # zeros, and poles, of a controller_tf
MAX_NAME_LENGTH = 100      # of a rig's name (the backend stores it)
MAX_DESIGN_ID = 2**31 - 1
# A run's size, checked before anything is allocated: steps, and the bytes of its signal rows
# (N_CHANNELS float64 per step; the engine holds them, its reference run and a spill file).
MAX_STEPS = 2_000_000
MAX_SIGNAL_BYTES = 256 * 2**20
# the law and realism keys a spec may set: the law's vmax is the rig's voltage_max, its z0/c12/k12
# the model's (MODEL.md); the A/D ranges are the sensors' (Realism defaults)
LAW_KEYS = ("sc", "feedback_sign", "coupling")
REALISM_KEYS = ("lvdt_noise_m", "loadcell_noise_n", "adc_bits", "extra_delay_steps", "seed")
# bounds of the numeric fields: (exclusive lower bound, inclusive upper bound)
_BOUNDS = {"scale": (0.0, MAX_SCALE), "dt": (0.0, MAX_DT), "duration": (0.0, MAX_DURATION_S)}
# the spec's fields that are simulation parameters (`SimulationParams`, same names)
_PARAMS_FIELDS = ("dt", "controller", "scale", "law", "controller_tf", "realism")


class SpecError(FieldError):
    """An invalid run spec: ``loc`` and ``msg`` of its first problem; ``errors`` every problem
    found (`FieldError`s, one per field, the first being this one's)."""

    def __init__(self, loc, msg: str | None = None, errors: tuple = ()):
        super().__init__(loc, msg)
        self.errors = tuple(errors) or (FieldError(self.loc, self.msg),)


def _bounded(name: str, v, errors: list) -> float | None:
    """A finite number within ``_BOUNDS[name]`` as float; else a problem appended, None returned."""
    lo, hi = _BOUNDS[name]
    if isinstance(v, bool) or not isinstance(v, int | float | np.integer | np.floating):
        problem = f"must be a number, got {v!r}"
    elif not math.isfinite(v):
        problem = f"must be finite, got {v!r}"
    elif not v > lo:
        problem = f"must be greater than {lo:g}, got {v!r}"
    elif v > hi:
        problem = f"must be less than or equal to {hi:g}, got {v!r}"
    else:
        return float(v)
    errors.append(FieldError((name,), problem))
    return None


def _block(name: str, v, cls, keys: tuple, errors: list):
    """A law/realism block: an instance of ``cls`` as is, or an object of some of ``keys``."""
    if isinstance(v, cls):
        return v
    if not isinstance(v, Mapping):
        errors.append(FieldError((name,), f"must be an object, got {v!r}"))
        return None
    unknown = sorted(set(v) - set(keys))
    if unknown:
        errors.append(FieldError((name, unknown[0]), f"unknown field (known: {', '.join(keys)})"))
        return None
    try:
        return cls(**v)
    except FieldError as exc:   # LawError, ParamsError: already located as ("law", key) ...
        errors.append(exc)
        return None


def _controller_tf(v, errors: list) -> ControllerTF | None:
    if v is None or isinstance(v, ControllerTF):
        return v
    if isinstance(v, Mapping):
        for key in ("zeros", "poles"):
            roots = v.get(key)
            if isinstance(roots, list | tuple) and len(roots) > MAX_TF_ROOTS:
                errors.append(FieldError(("controller_tf", key), f"at most {MAX_TF_ROOTS}, got {len(roots)}"))
                return None
    try:
        return ControllerTF.from_dict(v)
    except FieldError as exc:   # its own fields (gain, zeros[0], ...) or the object as a whole
        loc = exc.loc if exc.loc[:1] == ("controller_tf",) else ("controller_tf", *exc.loc)
        errors.append(FieldError(loc, exc.msg))
        return None


def _limits(v, errors: list) -> dict | None:
    """Limit overrides: `Limits` keys with finite numbers (hard limits are the rig's to apply)."""
    if not isinstance(v, Mapping):
        errors.append(FieldError(("limits",), f"must be an object, got {v!r}"))
        return None
    try:
        Limits.from_dict(v)
    except FieldError as exc:   # LimitsError at ("limits", key)
        errors.append(exc)
        return None
    return {k: (int(x) if k == "timeout_steps" else float(x)) for k, x in v.items()}


def _encode_root(r: complex) -> list[float]:
    return [float(r.real), float(r.imag)]


def check_size(dt: float, duration: float) -> int:
    """The steps of a run of ``duration`` s at step ``dt``, if within the caps.

    Parameters
    ----------
    dt : float
        Loop step [s], finite and > 0.
    duration : float
        Run length [s], finite and > 0.

    Returns
    -------
    int
        ``floor(duration / dt)`` steps.

    Raises
    ------
    SpecError
        loc ``dt`` when the run would exceed `MAX_STEPS` or `MAX_SIGNAL_BYTES` of signal rows
        (the message gives both figures and both caps), or dt/duration is not a positive number.
    """
    for name, v in (("dt", dt), ("duration", duration)):
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v <= 0:
            raise SpecError(name, f"must be a finite number > 0, got {v!r}")
    steps = math.floor(duration / dt + 1e-9)
    mib = (steps + 1) * N_CHANNELS * 8 / 2**20
    if steps > MAX_STEPS or mib > MAX_SIGNAL_BYTES / 2**20:
        raise SpecError("dt", f"{duration:g} s at dt {dt:g} s is {steps:.4g} steps "
                        f"({mib:.4g} MiB of signals); a run may have at most {MAX_STEPS} steps and "
                        f"{MAX_SIGNAL_BYTES // 2**20} MiB: raise dt or shorten duration")
    return steps


@dataclass(frozen=True)
class RunSpec:
    """One experiment run, as the engine takes it; checked on construction (`SpecError`).

    Parameters
    ----------
    record : str
        A built-in record name, an uploaded record's name (the backend resolves it), or (CLI) a
        file path.
    scale : float
        Ground-motion amplitude scale, in (0, 100].
    controller : str
        One of ``rt_engine.core.control.laws.CONTROLLERS``.
    controller_tf : ControllerTF or dict or None
        Overrides the paper's controller of a QFT law (``{gain, zeros, poles}``, complex numbers as
        ``[re, im]``, at most 50 zeros and 50 poles); only with a QFT controller.
    design_id : int or None
        Provenance: the saved design ``controller_tf`` came from (the backend resolves it); only
        with a QFT controller.
    law : LawParams or dict
        The law's ``sc``, ``feedback_sign``, ``coupling``.
    rig : str
        The rig's name (1..100 characters).
    mode : str
        ``fast`` or ``realtime`` (a hardware rig always runs in real time).
    dt : float
        Loop step, s: in (0, 0.01] and below the RK4 stability limit of the model (~8.9e-4 s).
    duration : float or None
        Run length, s, in (0, 600]; None: the whole record.
    limits : dict
        Overrides of the rig's limits (`rt_engine.core.safety.Limits` keys), tighter only: the rig
        refuses looser ones when the run is prepared.
    realism : Realism or dict
        Measurement imperfections (``REALISM_KEYS``).
    """

    record: str = DEFAULT_RECORD
    scale: float = DEFAULT_SCALE
    controller: str = "clipped-qft"
    controller_tf: ControllerTF | None = None
    design_id: int | None = None
    law: LawParams = field(default_factory=LawParams)
    rig: str = "virtual"
    mode: str = "fast"
    dt: float = 5e-4
    duration: float | None = None
    limits: dict = field(default_factory=dict)
    realism: Realism = field(default_factory=Realism)

    def __post_init__(self):
        errors: list[FieldError] = []
        ok = {}   # field -> its checked value (a field missing here had a problem)
        if isinstance(self.record, str) and self.record:
            ok["record"] = self.record
        else:
            errors.append(FieldError(("record",), f"must be a record name (or, for the engine, a file path), "
                                                  f"got {self.record!r}"))
        for name in ("scale", "dt"):
            ok[name] = _bounded(name, getattr(self, name), errors)
        ok["duration"] = None if self.duration is None else _bounded("duration", self.duration, errors)
        if self.controller in CONTROLLERS:
            ok["controller"] = self.controller
        else:
            errors.append(FieldError(("controller",), f"unknown {self.controller!r}; choose from "
                                                      f"{list(CONTROLLERS)}"))
        ok["controller_tf"] = _controller_tf(self.controller_tf, errors)
        d = self.design_id
        if d is None or (isinstance(d, int | np.integer) and not isinstance(d, bool)
                         and 1 <= d <= MAX_DESIGN_ID):
            ok["design_id"] = None if d is None else int(d)
        else:
            errors.append(FieldError(("design_id",), f"must be a design id in [1, {MAX_DESIGN_ID}] or null, "
                                                     f"got {d!r}"))
        ok["law"] = _block("law", self.law, LawParams, LAW_KEYS, errors)
        ok["realism"] = _block("realism", self.realism, Realism, REALISM_KEYS, errors)
        if isinstance(self.rig, str) and 0 < len(self.rig) <= MAX_NAME_LENGTH:
            ok["rig"] = self.rig
        else:
            errors.append(FieldError(("rig",), f"must be a rig name of 1..{MAX_NAME_LENGTH} characters, "
                                               f"got {self.rig!r}"))
        if self.mode in MODES:
            ok["mode"] = self.mode
        else:
            errors.append(FieldError(("mode",), f"must be one of {', '.join(MODES)}, got {self.mode!r}"))
        ok["limits"] = _limits(self.limits, errors)
        for name in ("controller_tf", "design_id"):   # a controller of its own: only for a QFT law
            if (ok.get(name) is not None and ok.get("controller") is not None
                    and ok["controller"] not in QFT_CONTROLLERS):
                errors.append(FieldError((name,), f"needs a QFT controller ({', '.join(QFT_CONTROLLERS)}), "
                                                  f"not {ok['controller']!r}"))
        if not errors:   # the model's own checks, e.g. dt against the RK4 stability limit
            try:
                params = SimulationParams(**{k: ok[k] for k in _PARAMS_FIELDS})
            except FieldError as exc:
                errors.append(exc)
        if not errors and ok.get("duration") is not None:   # without a duration: checked with the record
            try:
                check_size(ok["dt"], ok["duration"])
            except SpecError as exc:
                errors.append(FieldError(("duration",), exc.msg))   # the message names dt too
        if errors:
            first = errors[0]
            raise SpecError(first.loc, first.msg, errors)
        for name, value in ok.items():
            object.__setattr__(self, name, value)
        object.__setattr__(self, "_params", params)

    # --- JSON --------------------------------------------------------------------------
    @classmethod
    def from_dict(cls, d) -> RunSpec:
        """Check a spec object (``SPEC_KEYS``, each optional) and fill the defaults.

        Raises
        ------
        SpecError
            Naming the field (``loc``) of each problem (``errors``): not an object, an unknown
            field, a value out of its bounds, a combination the model refuses.
        """
        if not isinstance(d, Mapping):
            raise SpecError((), f"spec: must be a JSON object, got {type(d).__name__}")
        unknown = sorted(set(d) - SPEC_KEYS)
        if unknown:
            errors = [FieldError((k,), "unknown field") for k in unknown]
            raise SpecError(errors[0].loc, f"unknown field(s) {', '.join(unknown)}", errors)
        return cls(**d)

    def to_dict(self) -> dict:
        """The JSON form (the backend stores it, the claim hands it over; `from_dict` inverts it):
        complex numbers as ``[re, im]``."""
        tf = self.controller_tf
        if tf is not None:
            tf = {"gain": tf.gain, "zeros": [_encode_root(z) for z in tf.zeros],
                  "poles": [_encode_root(p) for p in tf.poles]}
        return {
            "record": self.record, "scale": self.scale, "controller": self.controller, "controller_tf": tf,
            "design_id": self.design_id, "law": {k: getattr(self.law, k) for k in LAW_KEYS}, "rig": self.rig,
            "mode": self.mode, "dt": self.dt, "duration": self.duration, "limits": dict(self.limits),
            "realism": {k: getattr(self.realism, k) for k in REALISM_KEYS},
        }

    def replace(self, **changes) -> RunSpec:
        """A copy with some fields changed (checked again)."""
        return dataclasses.replace(self, **changes)

    def with_controller(self, controller: str) -> RunSpec:
        """The same run under another controller; its own controller (``controller_tf``,
        ``design_id``) is kept only for a QFT law."""
        if controller in QFT_CONTROLLERS:
            return self.replace(controller=controller)
        return self.replace(controller=controller, controller_tf=None, design_id=None)

    def params(self) -> SimulationParams:
        """The simulation parameters of this run (built, and checked, on construction)."""
        return self._params

    @staticmethod
    def json_schema() -> dict:
        """JSON Schema of the spec object (types, defaults, bounds, choices) for API documents."""
        d = RunSpec()

        def num(name, desc, nullable=False):
            lo, hi = _BOUNDS[name]
            s = {"type": ["number", "null"] if nullable else "number", "exclusiveMinimum": lo, "maximum": hi}
            return {**s, "default": getattr(d, name), "description": desc}

        return {"type": "object", "additionalProperties": False, "properties": {
            "record": {"type": "string", "minLength": 1, "default": d.record,
                       "description": "a built-in or uploaded record's name"},
            "scale": num("scale", "ground-motion amplitude scale"),
            "controller": {"type": "string", "enum": list(CONTROLLERS), "default": d.controller},
            "controller_tf": {"type": ["object", "null"], "default": None,
                              "description": "{gain, zeros, poles} (complex as [re, im]) replacing a QFT "
                                             "law's controller"},
            "design_id": {"type": ["integer", "null"], "minimum": 1, "maximum": MAX_DESIGN_ID,
                          "default": None},
            "law": {"type": "object", "properties": {k: {"default": getattr(d.law, k)} for k in LAW_KEYS},
                    "additionalProperties": False},
            "rig": {"type": "string", "minLength": 1, "maxLength": MAX_NAME_LENGTH, "default": d.rig},
            "mode": {"type": "string", "enum": list(MODES), "default": d.mode},
            "dt": num("dt", "loop step, s (must be below the RK4 stability limit, ~8.9e-4)"),
            "duration": num("duration", "run length, s; null: the whole record", nullable=True),
            "limits": {"type": "object", "default": {}, "additionalProperties": {"type": "number"},
                       "propertyNames": {"enum": [f.name for f in fields(Limits)]},
                       "description": "overrides of the rig's limits (tighter only)"},
            "realism": {"type": "object", "additionalProperties": False,
                        "properties": {k: {"default": getattr(d.realism, k)} for k in REALISM_KEYS}},
        }}


SPEC_KEYS = frozenset(f.name for f in fields(RunSpec))
