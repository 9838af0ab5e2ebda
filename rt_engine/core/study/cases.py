"""The cases of a study: grid combinations x random samples, each resolved to its full parameters.

Case ``index = group * n_samples + sample``: ``group`` numbers the grid combinations (the last
axis varies fastest, as ``itertools.product``), ``sample`` the plants. Sample ``j`` draws its
perturbations from ``numpy.random.default_rng(SeedSequence(seed, spawn_key=(j,)))``, in the order
of ``random.params``: the same spec gives the same cases bit for bit, and every grid combination
sees the same N plants (common random numbers: controllers are compared on identical plants).
With ``nominal`` sample 0 is the unperturbed plant. With a design's template
(`rt_engine.core.study.template`) the samples are its vertices then interior points, each design
parameter applied to its simulation parameter as the factor ``q / q_nom`` before the
``random.params`` perturbations.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from rt_engine.core.control.laws import LawParams
from rt_engine.core.model.actuator import ActuatorParams
from rt_engine.core.model.building import StructureParams
from rt_engine.core.model.damper import BoucWenParams
from rt_engine.core.params import Realism
from rt_engine.core.study.spec import StudyError, StudySpec, parse_study
from rt_engine.core.study.template import template_point

__all__ = ["Case", "resolve_case", "iter_cases", "sample_deltas", "template_values", "group_values"]

_QFT = ("clipped-qft", "model-qft")


@dataclass(frozen=True)
class Case:
    """One case, resolved.

    Attributes
    ----------
    index, group, sample : int
    record : str
        Record name (built-in, uploaded, or a file path for the CLI).
    duration : float or None
    params : dict
        Every ``SimulationParams`` field (``SimulationParams.from_dict(params)`` builds it).
    varied : dict
        The grid values and random draws of this case, by parameter path.
    """

    index: int
    group: int
    sample: int
    record: str
    duration: float | None
    params: dict
    varied: dict

    def to_dict(self) -> dict:
        """JSON form (what a study stores with the case's result)."""
        return {"index": self.index, "group": self.group, "sample": self.sample, "record": self.record,
                "duration": self.duration, "params": self.params, "varied": self.varied}


@functools.lru_cache(maxsize=1)
def _defaults() -> dict:
    # the blocks' default dicts, built once (each to_dict is a dataclasses.asdict, ~0.1 ms)
    return {"law": LawParams().to_dict(), "realism": Realism().to_dict(), "damper": BoucWenParams().to_dict(),
            "actuator": ActuatorParams().to_dict(), "structure": StructureParams().to_dict()}


def _plain_copy(v):
    """A deep copy of a JSON-like value (dicts, lists, scalars): ~10x copy.deepcopy's speed."""
    if isinstance(v, dict):
        return {k: _plain_copy(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_plain_copy(x) for x in v]
    if isinstance(v, tuple):
        return tuple(_plain_copy(x) for x in v)
    return v


def _base_params(base: dict) -> tuple[str, float | None, dict]:
    dflt = _defaults()
    law = {**dflt["law"], **(base.get("law") or {})}
    realism = {**dflt["realism"], **(base.get("realism") or {})}
    params = {"dt": base.get("dt", 5e-4), "controller": base.get("controller", "clipped-qft"),
              "scale": base.get("scale", 0.4), "law": law, "controller_tf": base.get("controller_tf"),
              "realism": realism, "damper": dflt["damper"], "actuator": dflt["actuator"],
              "structure": dflt["structure"]}
    # a fresh copy: the case's params are the caller's to keep or change
    return base.get("record", "elcentro"), base.get("duration"), _plain_copy(params)


def group_values(spec: StudySpec, group: int) -> dict:
    """The grid value of each axis in grid combination ``group``."""
    out = {}
    for ax in reversed(spec.grid):
        group, i = divmod(group, len(ax.values))
        out[ax.param] = ax.values[i]
    return dict(reversed(list(out.items())))


def sample_deltas(spec: StudySpec, sample: int) -> list[float]:
    """Relative perturbations (fractions) of sample ``sample``, one per random parameter."""
    return _sample(spec, sample)[1]


def template_values(spec: StudySpec, sample: int) -> list[float] | None:
    """The design-parameter values of sample ``sample`` of the study's template (None without one;
    the design's nominal values for the nominal sample)."""
    return _sample(spec, sample)[0]


def _sample(spec: StudySpec, sample: int) -> tuple[list[float] | None, list[float]]:
    tpl = spec.template
    if spec.nominal:
        if sample == 0:
            return (None if tpl is None else [p["nominal"] for p in tpl["params"]]), [0.0] * len(spec.random)
        sample -= 1
    rng = np.random.default_rng(np.random.SeedSequence(spec.seed, spawn_key=(sample,)))
    q = None if tpl is None else template_point(tpl, sample, rng)
    out = []
    for r in spec.random:
        x = rng.uniform(-1.0, 1.0) if r.dist == "uniform" else rng.standard_normal()
        out.append(float(x) * r.pct / 100.0)
    return q, out


def resolve_case(spec, index: int) -> Case:
    """Case ``index`` of a study with all of its parameters.

    Parameters
    ----------
    spec : StudySpec or dict
    index : int
        0 .. ``spec.n_cases - 1``.

    Returns
    -------
    Case
        Its parameters are not yet checked by the core (:func:`rt_engine.core.study.run.run_case`
        does, and reports a bad combination as a failed case).
    """
    spec = parse_study(spec)
    if isinstance(index, bool) or not isinstance(index, int | np.integer) or not 0 <= index < spec.n_cases:
        raise StudyError(f"index: must be in [0, {spec.n_cases}), got {index!r}")
    group, sample = divmod(int(index), spec.n_samples)
    record, duration, params = _base_params(spec.base)
    varied = {}
    for path, v in group_values(spec, group).items():
        varied[path] = v
        if path == "record":
            record = v
        elif path == "duration":
            duration = v
        elif "." in path:
            block, name = path.split(".", 1)
            params[block] = {**params[block], name: v}
        else:
            params[path] = v
    if params["controller"] not in _QFT:
        params["controller_tf"] = None   # as a batch of POST /experiments does
    q, deltas = _sample(spec, sample)
    if q is not None:
        for p, value in zip(spec.template["params"], q, strict=True):
            block, name = p["to"].split(".", 1)
            params[block] = {**params[block], name: float(params[block][name]) * (value / p["nominal"])}
            varied[f"template.{p['name']}"] = value
            varied[p["to"]] = params[block][name]
    if spec.random:
        for r, delta in zip(spec.random, deltas, strict=True):
            block, name = r.param.split(".", 1)
            value = float(params[block][name]) * (1.0 + delta)
            params[block] = {**params[block], name: value}
            varied[r.param] = value
    return Case(int(index), group, sample, record, duration, params, varied)


def iter_cases(spec, indices=None):
    """Resolved cases, all of them or those of ``indices``."""
    spec = parse_study(spec)
    for i in range(spec.n_cases) if indices is None else indices:
        yield resolve_case(spec, i)
