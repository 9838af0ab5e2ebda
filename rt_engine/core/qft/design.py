"""Design descriptions (JSON/YAML-shaped dicts) → parsed designs → the JSON design result.

``evaluate_design(description) -> dict`` is the one entry point the CLI, the backend
(``POST /api/v1/designs``) and the browser's re-evaluation call use. The format of both sides
is documented in ``docs/qft.md``. Everything independent of the controller is cached (keyed by
the description without ``controller``/``prefilter``/``auto``), so re-evaluating after one
loop-shaping edit is fast.
"""

from __future__ import annotations

import copy
import json
from collections import OrderedDict
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from rt_engine.core.qft.bounds import phase_grid
from rt_engine.core.qft.controller import Zpk
from rt_engine.core.qft.loop import Evaluator
from rt_engine.core.qft.plant import DesignError, FrdPlant, UncertainParameter, UncertainPlant
from rt_engine.core.qft.presets import preset
from rt_engine.core.qft.specs import parse_spec
from rt_engine.core.qft.template import TemplateOptions, exact_template, parse_template_options

__all__ = ["Design", "parse_description", "evaluator_for", "evaluate_design", "TOP_FIELDS"]

TOP_FIELDS = {"preset", "name", "plant", "frd", "params", "nominal", "frequencies_hz", "specs",
              "phase_step_deg", "controller", "prefilter", "grid", "auto", "bounds_method", "edits",
              "auto_prefilter", "template"}
_CACHE: OrderedDict[str, Evaluator] = OrderedDict()
_CACHE_SIZE = 16


@dataclass
class Design:
    """A parsed design description."""

    name: str
    plant: UncertainPlant | FrdPlant
    omegas: np.ndarray
    specs: list
    phase_deg: np.ndarray
    dense: np.ndarray
    controller: Zpk | None
    prefilter: Zpk | None
    auto: dict | None
    method: str
    normalized: dict
    auto_prefilter: dict | None = None
    template: TemplateOptions = TemplateOptions()
    preset: str | None = None


def _number(raw, fld, positive=False):
    if isinstance(raw, bool) or not isinstance(raw, int | float) or not np.isfinite(raw):
        raise DesignError(f"{fld}: must be a finite number")
    if positive and raw <= 0:
        raise DesignError(f"{fld}: must be positive")
    return float(raw)


def _merge_preset(desc: Mapping) -> dict:
    if not isinstance(desc, Mapping):
        raise DesignError("description: expected a JSON object")
    unknown = set(desc) - TOP_FIELDS
    if unknown:
        raise DesignError(f"{sorted(unknown)[0]}: unknown field; allowed: {', '.join(sorted(TOP_FIELDS))}")
    d = dict(desc)
    if d.get("preset") is not None:
        if not isinstance(d["preset"], str):
            raise DesignError("preset: must be a string")
        base = preset(d["preset"])
        if "frd" in d:
            base.pop("plant", None)
            base.pop("params", None)
            base.pop("nominal", None)
        base.update({k: v for k, v in d.items() if k != "preset"})
        d = base
    return copy.deepcopy(d)


def _parse_params(raw) -> list[UncertainParameter]:
    if raw is None:
        return []
    if not isinstance(raw, Mapping):
        raise DesignError("params: expected an object name -> value | {interval, n} | {values}")
    out = []
    for name, v in raw.items():
        if not isinstance(name, str) or not name.isidentifier():
            raise DesignError(f"params.{name}: parameter names must be identifiers")
        if isinstance(v, Mapping):
            if "interval" in v:
                iv = v["interval"]
                if not isinstance(iv, list | tuple) or len(iv) != 2:
                    raise DesignError(f"params.{name}.interval: need [lo, hi]")
                lo = _number(iv[0], f"params.{name}.interval")
                hi = _number(iv[1], f"params.{name}.interval")
                unknown = set(v) - {"interval", "n", "spacing"}
                if unknown:
                    raise DesignError(f"params.{name}.{sorted(unknown)[0]}: unknown field; "
                                      "allowed: interval, n, spacing")
                out.append(UncertainParameter.interval(name, lo, hi, v.get("n", 5), v.get("spacing", "auto")))
            elif "values" in v:
                vals = v["values"]
                if not isinstance(vals, list | tuple):
                    raise DesignError(f"params.{name}.values: need a list of numbers")
                out.append(UncertainParameter.discrete(
                    name, [_number(x, f"params.{name}.values") for x in vals]))
            else:
                raise DesignError(f"params.{name}: need 'interval' or 'values'")
        else:
            out.append(UncertainParameter.discrete(name, [_number(v, f"params.{name}")]))
    return out


def _parse_frd(raw) -> FrdPlant:
    if not isinstance(raw, Mapping):
        raise DesignError("frd: expected {frequencies_hz, points, nominal}")
    try:
        f = np.asarray(raw["frequencies_hz"], dtype=float)
        pts = np.asarray(raw["points"], dtype=float)
        nom = np.asarray(raw["nominal"], dtype=float)
    except KeyError as exc:
        raise DesignError(f"frd.{exc.args[0]}: missing") from None
    except (TypeError, ValueError):
        raise DesignError("frd: frequencies_hz, points ([[[re, im], ...] per frequency]) and nominal "
                          "([[re, im] per frequency]) must be numeric") from None
    if f.ndim != 1 or f.size == 0 or np.any(f <= 0):
        raise DesignError("frd.frequencies_hz: need positive frequencies")
    if pts.ndim != 3 or pts.shape[2] != 2 or pts.shape[0] != f.size:
        if pts.ndim == 2 and pts.shape[1] == 0 or pts.size == 0:
            raise DesignError("frd.points: empty template")
        raise DesignError("frd.points: need [[[re, im], ...] per frequency]")
    if nom.shape != (f.size, 2):
        raise DesignError("frd.nominal: need [[re, im] per frequency]")
    return FrdPlant(2 * np.pi * f, pts[..., 0] + 1j * pts[..., 1], nom[:, 0] + 1j * nom[:, 1])


def parse_description(desc: Mapping) -> Design:
    """Validate a design description and build the plant, specs and controller.

    Parameters
    ----------
    desc : dict
        The description (see docs/qft.md); ``"preset"`` fills in every field not given.

    Returns
    -------
    Design

    Raises
    ------
    DesignError
        Naming the bad field.
    """
    d = _merge_preset(desc)
    name = d.get("name") or "design"
    if not isinstance(name, str):
        raise DesignError("name: must be a string")
    if "frd" in d and d["frd"] is not None:
        plant = _parse_frd(d["frd"])
        if "frequencies_hz" not in d:
            d["frequencies_hz"] = (plant.omega / (2 * np.pi)).tolist()
    else:
        pl = d.get("plant")
        if not isinstance(pl, Mapping):
            raise DesignError("plant: missing; need {num: [...], den: [...]} or an 'frd' template")
        nominal = d.get("nominal") or {}
        if not isinstance(nominal, Mapping):
            raise DesignError("nominal: expected an object name -> value")
        nominal = {k: _number(v, f"nominal.{k}") for k, v in nominal.items()}
        plant = UncertainPlant(pl.get("num"), pl.get("den"), _parse_params(d.get("params")), nominal)
        if plant.n_points == 0:
            raise DesignError("template: empty (no plant points)")
    freqs = d.get("frequencies_hz")
    if not isinstance(freqs, list | tuple) or not freqs:
        raise DesignError("frequencies_hz: need a non-empty list of design frequencies")
    f_hz = np.array([_number(x, "frequencies_hz", positive=True) for x in freqs])
    specs_raw = d.get("specs")
    if not isinstance(specs_raw, list | tuple) or not specs_raw:
        raise DesignError("specs: need a non-empty list of specs")
    specs = [parse_spec(s, i) for i, s in enumerate(specs_raw)]
    names = [s.name for s in specs]
    if len(set(names)) != len(names):
        raise DesignError("specs: duplicate spec names (set 'name')")
    step = _number(d.get("phase_step_deg", 1.0), "phase_step_deg", positive=True)
    phase = phase_grid(step)
    grid = d.get("grid") or {}
    if not isinstance(grid, Mapping):
        raise DesignError("grid: expected {f_min_hz, f_max_hz, n}")
    f_min = _number(grid.get("f_min_hz", min(f_hz.min() / 100, 0.01)), "grid.f_min_hz", positive=True)
    f_max = _number(grid.get("f_max_hz", max(f_hz.max() * 100, 100.0)), "grid.f_max_hz", positive=True)
    n = grid.get("n", 300)
    if isinstance(n, bool) or not isinstance(n, int) or not 10 <= n <= 5000:
        raise DesignError("grid.n: must be an integer in [10, 5000]")
    if f_max <= f_min:
        raise DesignError("grid.f_max_hz: must be above grid.f_min_hz")
    dense = 2 * np.pi * np.unique(np.concatenate([np.logspace(np.log10(f_min), np.log10(f_max), n), f_hz]))
    controller = Zpk.from_json(d["controller"]) if d.get("controller") is not None else None
    edits = d.get("edits")
    if edits is not None:
        from rt_engine.core.qft.shaping import apply_edits

        if controller is None:
            raise DesignError("edits: need a controller to edit (e.g. \"controller\": {\"gain\": 1})")
        controller = apply_edits(controller, edits, "edits")
    prefilter = Zpk.from_json(d["prefilter"], "prefilter") if d.get("prefilter") is not None else None
    auto = d.get("auto")
    if auto is True:
        auto = {}
    elif auto in (False, None):
        auto = None
    elif not isinstance(auto, Mapping):
        raise DesignError("auto: must be true/false or an options object")
    method = d.get("bounds_method", "numba")
    if method not in ("numpy", "numba", "numba-sort"):
        raise DesignError("bounds_method: must be 'numba' (default), 'numpy' or 'numba-sort'")
    apf = d.get("auto_prefilter")
    if apf is True:
        apf = {}
    elif apf in (False, None):
        apf = None
    elif not isinstance(apf, Mapping):
        raise DesignError("auto_prefilter: must be true/false or an options object")
    if apf is not None and not any(s.type == "tracking" for s in specs):
        raise DesignError("auto_prefilter: the design has no tracking spec")
    if apf is not None and controller is None and auto is None:
        raise DesignError("auto_prefilter: needs a controller (or \"auto\")")
    topts = parse_template_options(d.get("template"))
    d["name"] = name
    return Design(name, plant, 2 * np.pi * f_hz, specs, phase, dense, controller, prefilter,
                  dict(auto) if auto is not None else None, method, d,
                  dict(apf) if apf is not None else None, topts, desc.get("preset"))


def _cache_key(d: dict) -> str:
    key = {k: v for k, v in d.items()
           if k not in ("controller", "prefilter", "auto", "name", "edits", "auto_prefilter")}
    return json.dumps(key, sort_keys=True, default=str)


def evaluator_for(design: Design) -> Evaluator:
    """The (cached) controller-independent evaluator of a design."""
    key = _cache_key(design.normalized)
    ev = _CACHE.get(key)
    if ev is None:
        template = None
        if design.template.method == "exact" and isinstance(design.plant, UncertainPlant) \
                and any(p.kind == "interval" for p in design.plant.params):
            template = exact_template(design.plant, design.omegas, design.template, design.specs,
                                      design.phase_deg)
            design.plant.set_points(template.points)
        ev = Evaluator(design.plant, design.omegas, design.specs, design.phase_deg, design.dense,
                       method=design.method, template=template)
        _CACHE[key] = ev
        while len(_CACHE) > _CACHE_SIZE:
            _CACHE.popitem(last=False)
    else:
        _CACHE.move_to_end(key)
    return ev


def evaluate_design(description: Mapping, clock=None, parts: str = "all") -> dict:
    """Evaluate a design description: JSON in, JSON out.

    Parameters
    ----------
    description : dict
        See docs/qft.md ("Design description"). With ``"auto": true`` (or an options object)
        the automatic loop shaper replaces the controller (the given one seeds it); ``"edits"``
        are applied in order to the controller first; ``"auto_prefilter"`` designs the prefilter
        for the tracking specs (after auto shaping, if any).
    clock : callable, optional
        A monotonic clock (seconds) injected by the caller, e.g. ``time.monotonic``; it enforces
        the searches' ``time_limit_s`` and times them. The library itself reads no clock.
    parts : {"all", "analysis"}
        ``"analysis"``: only what depends on the controller (no templates, bounds, phase grid,
        loop curve or static validation limits) — what an interactive editor needs after an edit,
        once it holds the bounds.

    Returns
    -------
    dict
        The design result (docs/qft.md "Design result"), JSON-serialisable.

    Raises
    ------
    DesignError (a ValueError)
        Naming the bad field.
    """
    from rt_engine.core.qft.result import build_result

    design = parse_description(description)
    ev = evaluator_for(design)
    auto_report = None
    controller = design.controller
    if design.auto is not None:
        from rt_engine.core.qft.autoshape import autoshape

        auto_report = autoshape(ev, design.auto, seed_controller=controller, clock=clock)
        controller = auto_report["controller_zpk"]
    pf_report = None
    if design.auto_prefilter is not None:
        from rt_engine.core.qft.prefilter import design_prefilter

        pf_report = design_prefilter(ev, controller, design.auto_prefilter, clock=clock)
        design.prefilter = pf_report["prefilter_zpk"]
    if parts not in ("all", "analysis"):
        raise DesignError(f"parts: must be 'all' or 'analysis', got {parts!r}")
    return build_result(design, ev, controller, auto_report, pf_report, parts=parts)
