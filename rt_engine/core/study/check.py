"""Checking a study before it runs: the base spec as ``POST /experiments`` checks it (the core's
``prepare_run`` on the virtual rig), then each grid value on its own against the base.

A bad field is refused here (`StudyError` naming it: ``base.scale: ...``, ``grid[1].values[0]:
dt: ...``); a combination of individually valid values that the core refuses (rare: e.g. a step
too long for a perturbed actuator) becomes a failed case when it runs.
"""

from __future__ import annotations

from rt_engine.core.params import SimulationParams
from rt_engine.core.spec import RigProfile, prepare_run
from rt_engine.core.study.cases import Case, _base_params
from rt_engine.core.study.spec import StudyError, StudySpec, parse_study

__all__ = ["check_study"]


def _field_error(prefix: str, exc: Exception) -> StudyError:
    return StudyError(f"{prefix}.{exc}" if prefix else str(exc))


def check_study(spec, records: dict | None = None) -> StudySpec:
    """Check a study spec completely (see the module docstring).

    Parameters
    ----------
    spec : dict or StudySpec
    records : dict, optional
        Record name -> ``GroundMotion`` for records ``load_record`` cannot find (the backend's
        uploads); other names are loaded (built-in names, or files for the CLI).

    Returns
    -------
    StudySpec

    Raises
    ------
    StudyError
        Naming the field.
    """
    from rt_engine.core.model.ground_motion import load_record

    spec = parse_study(spec)
    records = dict(records or {})

    def record(name: str, where: str):
        if name not in records:
            try:
                records[name] = load_record(name)
            except ValueError as exc:
                raise StudyError(f"{where}: {exc}") from None
        return records[name]

    base = dict(spec.base)
    name, _, _ = _base_params(base)
    try:
        prepare_run(base, RigProfile(), record(name, "base.record"), envelope=False, reference=False)
    except StudyError:
        raise
    except (ValueError, TypeError) as exc:
        raise _field_error("base", exc) from None
    if spec.envelope_limits is not None:
        from rt_engine.core.safety import Limits

        try:
            Limits.from_dict(spec.envelope_limits)
        except ValueError as exc:
            raise StudyError(f"envelope_limits: {exc}") from None
    rec, dur, params = _base_params(base)
    nominal = Case(0, 0, 0, rec, dur, params, {})
    for i, ax in enumerate(spec.grid):
        for j, v in enumerate(ax.values):
            where = f"grid[{i}].values[{j}]"
            if ax.param == "record":
                record(v, where)
                continue
            case = _with_value(nominal, ax.param, v)
            try:
                SimulationParams.from_dict(case.params)
            except (ValueError, TypeError) as exc:
                raise StudyError(f"{where}: {exc}") from None
    return spec


def _with_value(case: Case, path: str, v) -> Case:
    params = dict(case.params)
    if "." in path:
        block, name = path.split(".", 1)
        params[block] = {**params[block], name: v}
    elif path != "duration":
        params[path] = v
    if params["controller"] not in ("clipped-qft", "model-qft"):
        params["controller_tf"] = None
    return Case(case.index, case.group, case.sample, case.record, case.duration, params, case.varied)
