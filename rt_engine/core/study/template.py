"""The random axis "the template of design D": a QFT design's uncertain plant, sampled in the
time domain (vertices of its parameter box + random interior points).

A QFT design describes its plant by uncertain parameters (``params``: intervals ``{"interval":
[lo, hi]}``, discrete sets ``{"values": [...]}``, constants; docs/qft.md). Each uncertain
parameter that has a counterpart in the simulation is mapped onto it as a **relative factor**:
the case's value of the simulation parameter is multiplied by ``q / q_nom`` (``q_nom``: the
design's ``nominal`` value of that parameter, else the interval's centre or the set's first
value). The default map (`DEFAULT_MAP`) knows the paper's plants (MODEL.md "QFT design presets"):

- ``m1`` -> ``structure.m1`` (floor 1 mass), ``c11`` -> ``structure.c1`` and ``k11`` ->
  ``structure.k1`` (the first story's damping and stiffness factors: the design's "first floor"
  plant, ±5 % in the paper-clipped preset);
- ``a1``, ``a2``, ``z0`` (the model-based design's linearisation of the damper over its voltage
  range and hysteretic state), ``S_F``, ``S_L`` (fixed scalings): not sampled -- the time-domain
  model spans them itself (the Bouc-Wen damper at every voltage); map one explicitly (e.g.
  ``{"a1": "damper.c0a"}``) to sample it anyway.

A parameter with neither a default nor an explicit entry is an error naming it
(``random.template.map.NAME``); ``null`` in the map leaves it to the model.

Samples, in this order: every vertex of the mapped parameters' box (interval ends x set values,
the last parameter varying fastest), then ``random.samples`` interior points, each parameter
``U(lo, hi)`` (or a uniform choice of a set's values) from the sample's own generator -- the same
``SeedSequence(seed, spawn_key=(j,))`` that also draws the sample's ``random.params`` afterwards.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from rt_engine.core.study.spec import RANDOM_PARAMS, StudyError

__all__ = ["DEFAULT_MAP", "parse_template", "template_from_description", "n_vertices", "template_point",
           "MAX_TEMPLATE_PARAMS"]

DEFAULT_MAP = {"m1": "structure.m1", "c11": "structure.c1", "k11": "structure.k1",
               "a1": None, "a2": None, "z0": None, "S_F": None, "S_L": None}
MAX_TEMPLATE_PARAMS = 12       # 2**12 vertices at most
_W = "random.template"


def template_from_description(description, mapping=None, where: str = _W) -> list[dict]:
    """The resolved template parameters of a QFT design description (see the module docstring).

    Parameters
    ----------
    description : dict
        A design description (``preset`` merged as the toolbox does).
    mapping : dict, optional
        Design parameter -> simulation parameter path or None, over `DEFAULT_MAP`.

    Returns
    -------
    list of dict
        ``{"name", "to", "nominal", "interval": [lo, hi]}`` or ``{..., "values": [...]}``, one per
        mapped uncertain parameter, in the design's order.
    """
    from rt_engine.core.qft.design import _merge_preset, _parse_params
    from rt_engine.core.qft.plant import DesignError

    if mapping is not None and not isinstance(mapping, dict):
        raise StudyError(f"{where}.map: must be an object design parameter -> simulation parameter or null")
    mapping = dict(mapping or {})
    try:
        d = _merge_preset(description)
        if "frd" in d and "plant" not in d:
            raise StudyError(f"{where}: the design's plant is measured frequency-response data: "
                             "it has no parameters to sample")
        params = _parse_params(d.get("params"))
        nominal = d.get("nominal") or {}
    except DesignError as exc:
        raise StudyError(f"{where}.description.{exc}") from None
    names = {p.name for p in params}
    if unknown := sorted(set(mapping) - names):
        raise StudyError(f"{where}.map.{unknown[0]}: the design has no parameter {unknown[0]!r} "
                         f"(its parameters: {', '.join(sorted(names)) or 'none'})")
    out, left = [], []
    for p in params:
        if p.kind == "fixed":
            continue
        if p.name in mapping:
            to = mapping[p.name]
        elif p.name in DEFAULT_MAP:
            to = DEFAULT_MAP[p.name]
        else:
            raise StudyError(f"{where}.map.{p.name}: the design's uncertain parameter {p.name!r} has no "
                             "default counterpart in the simulation: map it to a random parameter (e.g. "
                             "damper.c0a, structure.k1) or to null to leave it to the model")
        if to is None:
            left.append(p.name)
            continue
        if to not in RANDOM_PARAMS:
            raise StudyError(f"{where}.map.{p.name}: {to!r} cannot be sampled; random parameters are the "
                             "fields of damper, actuator and structure (e.g. structure.k1)")
        nom = nominal.get(p.name, p.centre)
        entry = {"name": p.name, "to": to, "nominal": float(nom)}
        if p.kind == "interval":
            entry["interval"] = [float(p.values[0]), float(p.values[-1])]
        else:
            entry["values"] = [float(v) for v in p.values]
        out.append(entry)
    if not out:
        raise StudyError(f"{where}: the design has no uncertain parameter mapped to the simulation"
                         + (f" ({', '.join(left)} are left to the time-domain model, which spans them: the "
                            "Bouc-Wen damper at every voltage)" if left else "")
                         + "; map one explicitly, e.g. {\"map\": {\"a1\": \"damper.c0a\"}}, "
                           "or use random.params")
    return out


def _entry(e, where: str) -> dict:
    if not isinstance(e, dict) or not ({"name", "to", "nominal"} <= set(e) <= {"name", "to", "nominal",
                                                                            "interval", "values"}) \
            or ("interval" in e) == ("values" in e):
        raise StudyError(f"{where}: must be {{name, to, nominal, interval: [lo, hi] | values: [...]}}")
    if not isinstance(e["name"], str) or not e["name"]:
        raise StudyError(f"{where}.name: must be a parameter name")
    if e["to"] not in RANDOM_PARAMS:
        raise StudyError(f"{where}.to: {e['to']!r} cannot be sampled; random parameters are the fields of "
                         "damper, actuator and structure (e.g. structure.k1)")
    nums = e["interval"] if "interval" in e else e["values"]
    if not isinstance(nums, list) or not nums or ("interval" in e and len(nums) != 2) or not all(
            isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)
            for x in nums + [e["nominal"]]):
        raise StudyError(f"{where}: interval [lo, hi] / values and nominal must be finite numbers")
    if "interval" in e and nums[0] > nums[1]:
        raise StudyError(f"{where}.interval: need lo <= hi, got {nums}")
    if e["nominal"] == 0:
        raise StudyError(f"{where}.nominal: the factor q / nominal needs a nominal value other than 0")
    out = {"name": e["name"], "to": e["to"], "nominal": float(e["nominal"])}
    out["interval" if "interval" in e else "values"] = [float(x) for x in nums]
    return out


def parse_template(t) -> dict:
    """Check a ``random.template`` and resolve it: ``{"design", "design_id", "params": [...]}``.

    Accepts the resolved form (``params``, what the backend stores for a saved design) or a
    design ``description`` (with an optional ``map``) that is resolved here (the CLI's way:
    ``{"description": {"preset": "paper-clipped"}}``).
    """
    if not isinstance(t, dict):
        raise StudyError(f"{_W}: must be {{\"description\": {{...}}, \"map\": {{...}}}} or "
                         "{\"design_id\": id} (REST)")
    unknown = set(t) - {"design", "design_id", "description", "map", "params"}
    if unknown:
        raise StudyError(f"{_W}: unknown field(s) {', '.join(sorted(unknown))}")
    design = t.get("design", "")
    if not isinstance(design, str) or len(design) > 200:
        raise StudyError(f"{_W}.design: a name of at most 200 characters")
    did = t.get("design_id")
    if did is not None and (isinstance(did, bool) or not isinstance(did, int)):
        raise StudyError(f"{_W}.design_id: must be an integer id")
    if "params" in t:
        if "description" in t or "map" in t:
            raise StudyError(f"{_W}: give either the resolved params or a description (+ map), not both")
        raw = t["params"]
        if not isinstance(raw, list):
            raise StudyError(f"{_W}.params: must be a list")
        params = [_entry(e, f"{_W}.params[{i}]") for i, e in enumerate(raw)]
    elif "description" in t:
        params = template_from_description(t["description"], t.get("map"))
        if not design and isinstance(t["description"], dict):
            design = str(t["description"].get("name") or t["description"].get("preset") or "")[:200]
    elif did is not None:
        raise StudyError(f"{_W}.design_id: only the REST API resolves saved designs; give the design's "
                         "description here")
    else:
        raise StudyError(f"{_W}: needs a description (or, in the REST API, a design_id)")
    if not params:
        raise StudyError(f"{_W}.params: no uncertain parameter to sample")
    if len(params) > MAX_TEMPLATE_PARAMS:
        raise StudyError(f"{_W}.params: {len(params)} uncertain parameters; at most {MAX_TEMPLATE_PARAMS}")
    seen = set()
    for i, p in enumerate(params):
        if p["to"] in seen:
            raise StudyError(f"{_W}.params[{i}].to: {p['to']!r} is the target of two design parameters")
        seen.add(p["to"])
    return {"design": design, "design_id": did, "params": params}


def _choices(p: dict) -> list[float]:
    return list(p["interval"]) if "interval" in p else list(p["values"])


def n_vertices(template: dict) -> int:
    """Vertices of the template's box (interval ends x set values; a degenerate interval counts once)."""
    return math.prod(len(set(_choices(p))) for p in template["params"])


def template_point(template: dict, j: int, rng: np.random.Generator) -> list[float]:
    """The design-parameter values of template sample ``j`` (a vertex, or an interior point drawn
    from ``rng``), in the order of ``template["params"]``."""
    ps = template["params"]
    nv = n_vertices(template)
    if j < nv:
        axes = [sorted(set(_choices(p)), key=_choices(p).index) for p in ps]
        return [float(x) for x in next(itertools.islice(itertools.product(*axes), j, None))]
    out = []
    for p in ps:
        if "interval" in p:
            out.append(float(rng.uniform(p["interval"][0], p["interval"][1])))
        else:
            out.append(float(p["values"][int(rng.integers(len(p["values"])))]))
    return out
