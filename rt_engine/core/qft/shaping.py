"""Interactive loop-shaping edits: pure functions on a controller
(:class:`~rt_engine.core.qft.controller.Zpk`).

A controller being shaped is a root-form gain times a list of **elements**, each with a stable id
(the UI addresses "the 2nd pole" as ``"p2"``):

============== ====== ==================================================== =========================
kind           prefix parameters                                           factor (unit DC gain)
============== ====== ==================================================== =========================
real_pole      p      ``p`` (root, rad/s)                                  ``−p/(s − p)`` (1/s if p=0)
real_zero      z      ``z`` (root, rad/s)                                  ``(s − z)/(−z)`` (s if z=0)
complex_pole   cp     ``wn`` > 0, ``zeta`` ∈ (0, 1]                        ``wn²/(s² + 2ζ wn s + wn²)``
complex_zero   cz     ``wn`` > 0, ``zeta`` ∈ (0, 1]                        ``(s² + 2ζ wn s + wn²)/wn²``
lead_lag       ll     ``w`` > 0 (rad/s), ``phase_deg`` ∈ (−90, 90), ≠ 0     ``(s/wz + 1)/(s/wp + 1)``
notch          n      ``wn`` > 0, ``depth_db`` > 0, ``width`` ∈ (0, 1]      ``(s²+2ζz wn s+wn²)/(…ζp…)``
============== ====== ==================================================== =========================

Lead/lag: ``a = (1 + sin φ)/(1 − sin φ)``, ``wz = w/√a``, ``wp = w·√a``: the phase is extremal at
``w`` and equals φ there (lead φ > 0, lag φ < 0). Notch: ``ζp = width``, ``ζz = ζp·10^(−depth/20)``,
so ``|N(j wn)| = −depth_db`` dB. Every element has unit DC gain, so adding, moving or removing
one keeps the controller's DC (Bode) gain and changes the root-form ``gain`` by the element's
normaliser; removing an element restores the controller it was added to.

Ids: a controller without elements is first decomposed (each real root → ``p``/``z`` element,
each conjugate pair → ``cp``/``cz``, numbered from 1 in list order); new elements get the next
number after the highest of their prefix; no edit ever renames another element.

The JSON entry point is :func:`apply_edit` (``{"op": ..., ...}`` on a controller dict).
"""

from __future__ import annotations

import re
from collections.abc import Mapping

import numpy as np

from rt_engine.core.qft.controller import Zpk
from rt_engine.core.qft.plant import DesignError

__all__ = ["KINDS", "OPS", "elements_of", "from_elements", "set_gain", "scale_gain", "add_real_pole",
           "add_real_zero", "add_complex_pair", "add_lead_lag", "add_notch", "move", "remove", "apply_edit",
           "apply_edits", "element_roots"]

KINDS = {"real_pole": "p", "real_zero": "z", "complex_pole": "cp", "complex_zero": "cz", "lead_lag": "ll",
         "notch": "n"}
_PARAMS = {"real_pole": ("p",), "real_zero": ("z",), "complex_pole": ("wn", "zeta"),
           "complex_zero": ("wn", "zeta"), "lead_lag": ("w", "phase_deg"),
           "notch": ("wn", "depth_db", "width")}
OPS = ("set_gain", "scale_gain", "add_real_pole", "add_real_zero", "add_complex_pair", "add_lead_lag",
       "add_notch", "move", "remove")


# ---------------------------------------------------------------------------------------- validation
def _num(v, fld):
    if isinstance(v, bool) or not isinstance(v, int | float | np.floating | np.integer) or not np.isfinite(v):
        raise DesignError(f"{fld}: must be a finite number")
    return float(v)


def _check_params(kind: str, p: Mapping, fld: str, strict: bool = True) -> dict:
    """Validate an element's parameters; ``strict=False`` (decomposed roots) allows any damping."""
    out = {}
    for key in _PARAMS[kind]:
        if key not in p:
            raise DesignError(f"{fld}.{key}: missing")
        out[key] = _num(p[key], f"{fld}.{key}")
    if kind in ("complex_pole", "complex_zero", "notch"):
        if out["wn"] <= 0:
            raise DesignError(f"{fld}.wn: must be positive, got {out['wn']}")
    if kind in ("complex_pole", "complex_zero"):
        lo = 0.0 if strict else -1.0
        if not lo < out["zeta"] <= 1.0:
            raise DesignError(f"{fld}.zeta: must be in (0, 1], got {out['zeta']}")
    if kind == "lead_lag":
        if out["w"] <= 0:
            raise DesignError(f"{fld}.w: must be positive, got {out['w']}")
        if not -90.0 < out["phase_deg"] < 90.0 or out["phase_deg"] == 0.0:
            raise DesignError(f"{fld}.phase_deg: must be in (-90, 90) and non-zero, got {out['phase_deg']}")
    if kind == "notch":
        if out["depth_db"] <= 0:
            raise DesignError(f"{fld}.depth_db: must be positive (attenuation in dB), got {out['depth_db']}")
        if not 0.0 < out["width"] <= 1.0:
            raise DesignError(f"{fld}.width: must be in (0, 1] (pole damping ratio), got {out['width']}")
    return out


# ---------------------------------------------------------------------------------------- elements
def _pair(wn, zeta):
    re_, im = -zeta * wn, wn * np.sqrt(max(1.0 - zeta * zeta, 0.0))
    return [complex(re_, im), complex(re_, -im)]


def element_roots(el: Mapping) -> tuple[list[complex], list[complex], float]:
    """Zeros, poles and DC normaliser ``n`` of an element (its factor is ``n·∏(s−z)/∏(s−p)``).

    Parameters
    ----------
    el : dict
        ``{"id", "kind", **params}``.

    Returns
    -------
    zeros, poles : list of complex
    norm : float
        Multiplies the root-form gain so that the element has unit DC gain.
    """
    kind = el["kind"]
    if kind == "real_pole":
        p = el["p"]
        return [], [complex(p)], (-p if p != 0 else 1.0)
    if kind == "real_zero":
        z = el["z"]
        return [complex(z)], [], (1.0 / -z if z != 0 else 1.0)
    if kind == "complex_pole":
        return [], _pair(el["wn"], el["zeta"]), el["wn"] ** 2
    if kind == "complex_zero":
        return _pair(el["wn"], el["zeta"]), [], 1.0 / el["wn"] ** 2
    if kind == "lead_lag":
        s = np.sin(np.radians(el["phase_deg"]))
        a = (1.0 + s) / (1.0 - s)
        wz, wp = el["w"] / np.sqrt(a), el["w"] * np.sqrt(a)
        return [complex(-wz)], [complex(-wp)], wp / wz
    if kind == "notch":
        zp = el["width"]
        zz = zp * 10 ** (-el["depth_db"] / 20)
        return _pair(el["wn"], zz), _pair(el["wn"], zp), 1.0
    raise DesignError(f"kind: unknown element kind {kind!r}; one of {', '.join(KINDS)}")


def _decompose(G: Zpk) -> list[dict]:
    """Elements of a controller without an element list: one per real root / conjugate pair."""
    out: list[dict] = []
    counters = {k: 0 for k in KINDS.values()}
    for roots, real_kind, cplx_kind, key in ((G.poles, "real_pole", "complex_pole", "p"),
                                              (G.zeros, "real_zero", "complex_zero", "z")):
        used = np.zeros(roots.size, bool)
        for i, r in enumerate(roots):
            if used[i]:
                continue
            used[i] = True
            if abs(r.imag) <= 1e-9 * max(1.0, abs(r)):
                kind, params = real_kind, {key: float(r.real)}
            else:
                cand = [j for j in range(roots.size) if not used[j]]
                j = min(cand, key=lambda j: abs(roots[j] - np.conj(r)))
                used[j] = True
                wn = float(abs(r))
                kind, params = cplx_kind, {"wn": wn, "zeta": float(-r.real / wn)}
            counters[KINDS[kind]] += 1
            out.append({"id": f"{KINDS[kind]}{counters[KINDS[kind]]}", "kind": kind, **params})
    return out


def elements_of(G: Zpk) -> list[dict]:
    """The controller's element list (decomposing a plain root-form controller first)."""
    els = getattr(G, "elements", None)
    return [dict(e) for e in els] if els else _decompose(G)


def _build(gain: float, elements: list[dict], delay: float, fld: str = "edit") -> Zpk:
    zeros, poles = [], []
    for e in elements:
        z, p, _ = element_roots(e)
        zeros += z
        poles += p
    if len(zeros) > len(poles):
        raise DesignError(f"{fld}: improper result ({len(zeros)} zeros > {len(poles)} poles)")
    if not np.isfinite(gain):
        raise DesignError(f"{fld}: gain overflow")
    G = Zpk(gain, np.array(zeros, complex), np.array(poles, complex), delay)
    G.elements = tuple(dict(e) for e in elements)
    return G


def from_elements(gain, elements, delay: float = 0.0, field_name: str = "controller.elements") -> Zpk:
    """A controller from its root-form gain and JSON element list (validated)."""
    if not isinstance(elements, list | tuple):
        raise DesignError(f"{field_name}: expected a list of elements")
    out, seen = [], set()
    for i, e in enumerate(elements):
        fld = f"{field_name}[{i}]"
        if not isinstance(e, Mapping):
            raise DesignError(f"{fld}: expected an object {{id, kind, ...}}")
        kind = e.get("kind")
        if kind not in KINDS:
            raise DesignError(f"{fld}.kind: unknown element kind {kind!r}; one of {', '.join(KINDS)}")
        eid = e.get("id")
        if not isinstance(eid, str) or not re.fullmatch(rf"{KINDS[kind]}[1-9][0-9]*", eid):
            raise DesignError(f"{fld}.id: must be '{KINDS[kind]}<n>' for a {kind}, got {eid!r}")
        if eid in seen:
            raise DesignError(f"{fld}.id: duplicate id {eid!r}")
        seen.add(eid)
        unknown = set(e) - {"id", "kind", *_PARAMS[kind]}
        if unknown:
            raise DesignError(f"{fld}.{sorted(unknown)[0]}: unknown field for a {kind}")
        out.append({"id": eid, "kind": kind, **_check_params(kind, e, fld, strict=False)})
    return _build(_num(gain, field_name.rsplit(".", 1)[0] + ".gain"), out, delay, field_name)


def _next_id(elements, kind):
    pre = KINDS[kind]
    nums = [int(e["id"][len(pre):]) for e in elements if e["kind"] == kind]
    return f"{pre}{max(nums, default=0) + 1}"


def _add(G: Zpk, kind: str, params: Mapping, fld: str) -> Zpk:
    els = elements_of(G)
    new = {"id": _next_id(els, kind), "kind": kind, **_check_params(kind, params, fld)}
    _, _, norm = element_roots(new)
    return _build(G.gain * norm, els + [new], G.delay, f"{fld}.op")


# ---------------------------------------------------------------------------------------- operations
def set_gain(G: Zpk, gain: float, field_name: str = "gain") -> Zpk:
    """The controller with root-form gain ``gain`` (elements unchanged)."""
    return _build(_num(gain, field_name), elements_of(G), G.delay)


def scale_gain(G: Zpk, db: float, field_name: str = "db") -> Zpk:
    """The controller with its gain multiplied by ``10^(db/20)``."""
    return _build(G.gain * 10 ** (_num(db, field_name) / 20), elements_of(G), G.delay)


def add_real_pole(G: Zpk, p: float, field_name: str = "edit") -> Zpk:
    """Append a real pole at ``s = p`` (rad/s; p < 0 is stable) with unit DC gain."""
    return _add(G, "real_pole", {"p": p}, field_name)


def add_real_zero(G: Zpk, z: float, field_name: str = "edit") -> Zpk:
    """Append a real zero at ``s = z`` (rad/s; z < 0 is minimum phase) with unit DC gain."""
    return _add(G, "real_zero", {"z": z}, field_name)


def add_complex_pair(G: Zpk, kind: str, wn: float, zeta: float, field_name: str = "edit") -> Zpk:
    """Append a complex pole or zero pair ``s² + 2ζ wn s + wn²`` with unit DC gain.

    Parameters
    ----------
    kind : {"pole", "zero"}
    wn : float
        Natural frequency (rad/s), > 0.
    zeta : float
        Damping ratio in (0, 1].
    """
    if kind not in ("pole", "zero"):
        raise DesignError(f"{field_name}.kind: must be 'pole' or 'zero', got {kind!r}")
    return _add(G, f"complex_{kind}", {"wn": wn, "zeta": zeta}, field_name)


def add_lead_lag(G: Zpk, w_center: float, phase_deg: float, field_name: str = "edit") -> Zpk:
    """Append a lead (``phase_deg`` > 0) or lag (< 0) zero/pole pair, extremal phase at ``w_center``."""
    return _add(G, "lead_lag", {"w": w_center, "phase_deg": phase_deg}, field_name)


def add_notch(G: Zpk, wn: float, depth_db: float, width: float, field_name: str = "edit") -> Zpk:
    """Append a notch at ``wn``: ``depth_db`` dB down at ``wn``, pole damping ratio ``width``."""
    return _add(G, "notch", {"wn": wn, "depth_db": depth_db, "width": width}, field_name)


def _find(els, element_id, fld):
    for i, e in enumerate(els):
        if e["id"] == element_id:
            return i
    ids = ", ".join(e["id"] for e in els) or "none"
    raise DesignError(f"{fld}: unknown element id {element_id!r}; ids: {ids}")


def move(G: Zpk, element_id: str, new_value, field_name: str = "edit") -> Zpk:
    """Move an element, keeping its id, its place in the list and the controller's DC gain.

    Parameters
    ----------
    element_id : str
        E.g. ``"p2"``.
    new_value : float or dict
        A real pole/zero: the new root; otherwise a dict of the parameters to change
        (e.g. ``{"w": 12}`` for a lead/lag keeps its phase).
    """
    els = elements_of(G)
    i = _find(els, element_id, f"{field_name}.id")
    old = els[i]
    kind = old["kind"]
    if isinstance(new_value, Mapping):
        unknown = set(new_value) - set(_PARAMS[kind])
        if unknown:
            raise DesignError(f"{field_name}.{sorted(unknown)[0]}: not a parameter of a {kind} "
                              f"({', '.join(_PARAMS[kind])})")
        params = {**{k: old[k] for k in _PARAMS[kind]}, **new_value}
    elif len(_PARAMS[kind]) == 1:
        params = {_PARAMS[kind][0]: new_value}
    else:
        raise DesignError(f"{field_name}.value: a {kind} needs {{{', '.join(_PARAMS[kind])}}}")
    new = {"id": old["id"], "kind": kind, **_check_params(kind, params, field_name)}
    gain = G.gain / element_roots(old)[2] * element_roots(new)[2]
    return _build(gain, els[:i] + [new] + els[i + 1:], G.delay, field_name)


def remove(G: Zpk, element_id: str, field_name: str = "edit") -> Zpk:
    """Remove an element (its roots and its DC normaliser)."""
    els = elements_of(G)
    i = _find(els, element_id, f"{field_name}.id")
    gain = G.gain / element_roots(els[i])[2]
    return _build(gain, els[:i] + els[i + 1:], G.delay, f"{field_name}.op")


# ---------------------------------------------------------------------------------------- JSON entry
_OP_FIELDS = {"set_gain": {"gain"}, "scale_gain": {"db"}, "add_real_pole": {"p"}, "add_real_zero": {"z"},
              "add_complex_pair": {"kind", "wn", "zeta"}, "add_lead_lag": {"w", "phase_deg"},
              "add_notch": {"wn", "depth_db", "width"}, "move": {"id", "value"}, "remove": {"id"}}
_MOVE_KEYS = {"p", "z", "wn", "zeta", "w", "phase_deg", "depth_db", "width"}


def _edit_zpk(G: Zpk, edit: Mapping, fld: str) -> Zpk:
    if not isinstance(edit, Mapping):
        raise DesignError(f"{fld}: expected an object {{op, ...}}")
    op = edit.get("op")
    if op not in _OP_FIELDS:
        raise DesignError(f"{fld}.op: unknown op {op!r}; one of {', '.join(OPS)}")
    allowed = {"op"} | _OP_FIELDS[op] | (_MOVE_KEYS if op == "move" else set())
    unknown = set(edit) - allowed
    if unknown:
        raise DesignError(f"{fld}.{sorted(unknown)[0]}: unknown field for op {op!r}")
    need = _OP_FIELDS[op] - ({"value"} if op == "move" else set())
    for key in sorted(need):
        if key not in edit:
            raise DesignError(f"{fld}.{key}: missing for op {op!r}")
    if op == "set_gain":
        return set_gain(G, edit["gain"], f"{fld}.gain")
    if op == "scale_gain":
        return scale_gain(G, edit["db"], f"{fld}.db")
    if op == "add_real_pole":
        return add_real_pole(G, _num(edit["p"], f"{fld}.p"), fld)
    if op == "add_real_zero":
        return add_real_zero(G, _num(edit["z"], f"{fld}.z"), fld)
    if op == "add_complex_pair":
        return add_complex_pair(G, edit["kind"], edit["wn"], edit["zeta"], fld)
    if op == "add_lead_lag":
        return add_lead_lag(G, edit["w"], edit["phase_deg"], fld)
    if op == "add_notch":
        return add_notch(G, edit["wn"], edit["depth_db"], edit["width"], fld)
    if not isinstance(edit["id"], str):
        raise DesignError(f"{fld}.id: must be a string element id")
    if op == "remove":
        return remove(G, edit["id"], fld)
    value = edit.get("value")
    inline = {k: edit[k] for k in _MOVE_KEYS if k in edit}
    if value is None and not inline:
        raise DesignError(f"{fld}.value: missing for op 'move' (a number, or the parameters to change)")
    if value is None:
        value = inline
    return move(G, edit["id"], value, fld)


def apply_edits(G: Zpk, edits, field_name: str = "edits") -> Zpk:
    """Apply a list of JSON edits in order (errors name ``edits[i].<field>``)."""
    if not isinstance(edits, list | tuple):
        raise DesignError(f"{field_name}: expected a list of edits")
    for i, e in enumerate(edits):
        G = _edit_zpk(G, e, f"{field_name}[{i}]")
    return G


def apply_edit(controller: Mapping, edit: Mapping, field_name: str = "edit") -> dict:
    """JSON entry: apply one edit to a controller dict and return the new controller dict.

    Parameters
    ----------
    controller : dict
        ``{"gain", "zeros", "poles", "delay"?, "elements"?}`` (the ``controller`` of a design
        description or result).
    edit : dict
        ``{"op": "set_gain", "gain"}``, ``{"op": "scale_gain", "db"}``, ``{"op": "add_real_pole", "p"}``,
        ``{"op": "add_real_zero", "z"}``, ``{"op": "add_complex_pair", "kind": "pole"|"zero", "wn", "zeta"}``,
        ``{"op": "add_lead_lag", "w", "phase_deg"}``, ``{"op": "add_notch", "wn", "depth_db", "width"}``,
        ``{"op": "move", "id", "value"}`` (or the changed parameters inline) or ``{"op": "remove", "id"}``.

    Returns
    -------
    dict
        The edited controller, with its ``elements`` (ids) listed.

    Raises
    ------
    DesignError (a ValueError)
        Naming the bad field, e.g. ``edit.zeta: must be in (0, 1]``.
    """
    G = Zpk.from_json(controller)
    return _edit_zpk(G, edit, field_name).to_json()
