"""Studies, user side: create (resolve records and designs, check with the core), list, read,
cancel, query the cases, summarise. The study-runner side is `backend.crud.study_runs`."""

from __future__ import annotations

import re
from datetime import timedelta

import numpy as np
from sqlalchemy import asc, desc, func, select
from sqlalchemy.orm import Session

from backend.core.db import utcnow
from backend.crud.audit import audit
from backend.crud.errors import Conflict, Invalid, NotFound
from backend.crud.experiments import _resolve_record, _with_design, effective_limits
from backend.models import Design, Record, Study, StudyCase, StudyState
from backend.models.studies import INDEX_COLUMNS, STUDY_FINAL_STATES
from backend.schemas.experiments import UploadRef, tf_to_json
from backend.schemas.studies import StudyCreate

__all__ = ["create_study", "list_studies", "get_study", "cancel_study", "study_public", "query_cases",
           "case_public", "summary", "parse_where", "record_rows", "design_template", "design_law",
           "STALE_AFTER_S"]

STALE_AFTER_S = 30.0   # a running study whose runner is silent this long is claimable by another


def _loc(field: str) -> tuple:
    """``grid[1].values[0]`` -> ("body", "grid", 1, "values", 0)."""
    out: list = ["body"]
    for part in field.split("."):
        m = re.fullmatch(r"([A-Za-z_]\w*)((?:\[\d+\])*)", part)
        if not m:
            return ("body",)
        out.append(m.group(1))
        out += [int(i) for i in re.findall(r"\[(\d+)\]", m.group(2))]
    return tuple(out)


def _study_error(exc: Exception) -> Invalid:
    msg = str(exc)
    field, _, rest = msg.partition(": ")
    if rest and field != "study" and re.fullmatch(r"[\w.\[\]]+", field):
        return Invalid(_loc(field), rest)
    return Invalid(("body",), msg)


def _record_name(session: Session, ref, loc: tuple) -> str:
    if isinstance(ref, dict):
        ref = UploadRef(**ref) if set(ref) == {"upload_id"} else ref
    if not isinstance(ref, str | UploadRef):
        raise Invalid(loc, f"a record name or {{\"upload_id\": id}}, got {ref!r}")
    return _resolve_record(session, ref, loc).name


def _design_tf(session: Session, design_id, loc: tuple) -> dict:
    if isinstance(design_id, bool) or not isinstance(design_id, int):
        raise Invalid(loc, f"a design id, got {design_id!r}")
    design = session.get(Design, design_id)
    if design is None:
        raise Invalid(loc, f"no design with id {design_id}")
    if not design.controller_tf:
        raise Invalid(loc, f"design {design_id} has no controller")
    return tf_to_json(design.controller_tf)


def _normalise(session: Session, body: StudyCreate) -> dict:
    """The core's study spec: records by name, designs as their controllers, effective limits."""
    spec = _with_design(session, body.base.spec)
    if spec.rig != "virtual":
        raise Invalid(("body", "base", "rig"), f"a study runs on the virtual rig only, got {spec.rig!r}")
    if spec.mode != "fast":
        raise Invalid(("body", "base", "mode"), "a study runs in fast mode (the compiled whole-run kernel)")
    base = spec.to_dict()
    base["record"] = _record_name(session, body.base.record, ("body", "base", "record"))
    for k in ("design_id", "rig", "mode"):
        base.pop(k, None)
    grid = []
    for i, ax in enumerate(body.grid):
        values, param = list(ax.values), ax.param
        loc = ("body", "grid", i, "values")
        if param == "record":
            values = [_record_name(session, v, loc + (j,)) for j, v in enumerate(values)]
        elif param == "design_id":
            param = "controller_tf"
            values = [_design_tf(session, v, loc + (j,)) for j, v in enumerate(values)]
        grid.append({"param": param, "values": values})
    _, eff, beyond = effective_limits(session, body.envelope_rig or "virtual", spec.limits)
    if beyond:
        raise Invalid(("body", "base", "limits"), "; ".join(beyond))
    d = {"name": body.name, "base": base, "grid": grid, "thresholds": dict(body.thresholds),
         "envelope_limits": eff}
    if body.random is not None:
        d["random"] = body.random.model_dump(exclude_none=True)
        if body.random.template is not None:
            d["random"]["template"] = _template(session, body.random.template)
    return d


def _template(session: Session, t) -> dict:
    """A saved design's template, resolved for the core (its uncertain parameters, mapped)."""
    return design_template(session, t.design_id, t.map, ("body", "random", "template", "design_id"))


def design_template(session: Session, design_id: int, mapping: dict | None, loc: tuple,
                    missing=Invalid) -> dict:
    """``{"design", "design_id", "params"}``: a saved design's uncertain plant parameters mapped onto
    the simulation (``rt_engine.core.study.template``); ``missing`` is raised for an unknown id."""
    from rt_engine.core.study import StudyError
    from rt_engine.core.study.template import template_from_description

    design = session.get(Design, design_id)
    if design is None:
        raise missing(loc, f"no design with id {design_id}") if missing is Invalid else missing(
            f"design {design_id} not found")
    try:
        params = template_from_description(design.description, mapping)
    except StudyError as exc:
        raise _study_error(exc) from None
    return {"design": design.name, "design_id": design.id, "params": params}


def design_law(design: Design) -> str:
    """The law a saved design's controller is for: model-qft for the model-based plant (its
    numerator carries z0, as the paper-model preset's), else clipped-qft."""
    d = design.description or {}
    if d.get("preset") == "paper-model":
        return "model-qft"
    num = (d.get("plant") or {}).get("num") or []
    return "model-qft" if any("z0" in str(x) for x in num) else "clipped-qft"


def record_rows(session: Session, spec: dict) -> list[Record]:
    """The records a study's cases use (base and grid)."""
    names = {spec["base"].get("record", "elcentro")}
    for ax in spec.get("grid", []):
        if ax["param"] == "record":
            names |= set(ax["values"])
    return list(session.scalars(select(Record).where(Record.name.in_(sorted(names)))).all())


def _ground_motions(rows: list[Record]) -> dict:
    from rt_engine.core.model.ground_motion import GroundMotion

    return {r.name: GroundMotion(r.name, r.dt, np.frombuffer(r.accel_g, dtype="<f8"), 0.4, r.source)
            for r in rows}


def create_study(session: Session, body: StudyCreate, actor: str, user_id: int | None) -> Study:
    """Check a study (schema, lab, then the core's ``check_study``) and queue it."""
    from rt_engine.core.study import StudyError, check_study

    d = _normalise(session, body)
    try:
        spec = check_study(d, _ground_motions(record_rows(session, d)))
    except StudyError as exc:
        raise _study_error(exc) from None
    study = Study(name=body.name, spec=spec.to_dict(), request=body.model_dump(mode="json"),
                  n_cases=spec.n_cases, created_by=user_id)
    session.add(study)
    session.flush()
    audit(session, actor, "study.create", f"study:{study.id}", {"n_cases": spec.n_cases}, user_id)
    session.commit()
    return study


def list_studies(session: Session, states: list[str] | None, skip: int, limit: int):
    q, cq = select(Study), select(func.count()).select_from(Study)
    if states:
        q, cq = q.where(Study.state.in_(states)), cq.where(Study.state.in_(states))
    rows = session.scalars(q.order_by(Study.id.desc()).offset(skip).limit(limit)).all()
    return rows, session.scalar(cq)


def get_study(session: Session, study_id: int) -> Study:
    s = session.get(Study, study_id)
    if s is None:
        raise NotFound(f"study {study_id} not found")
    return s


def study_public(s: Study) -> dict:
    """The public view: counters, progress, throughput, ETA."""
    running = s.state == StudyState.running.value
    eta = None
    if running and s.cases_per_s:
        eta = max(0, s.n_cases - s.n_done) / s.cases_per_s
    cutoff = utcnow() - timedelta(seconds=STALE_AFTER_S)
    stale = bool(running and s.last_heartbeat and s.last_heartbeat < cutoff)
    return {"id": s.id, "name": s.name, "state": s.state, "n_cases": s.n_cases, "n_done": s.n_done,
            "n_failed": s.n_failed, "n_tripped": s.n_tripped,
            "progress": s.n_done / s.n_cases if s.n_cases else 1.0,
            "cases_per_s": s.cases_per_s, "eta_s": eta, "runner": s.runner, "claims": s.claims,
            "created_at": s.created_at, "started_at": s.started_at, "finished_at": s.finished_at,
            "last_heartbeat": s.last_heartbeat,
            "reason": s.reason or ("runner silent: waiting for a runner to resume it" if stale else None),
            "spec": s.spec}


def cancel_study(session: Session, s: Study, actor: str, user_id: int | None) -> Study:
    if s.state in STUDY_FINAL_STATES:
        raise Conflict(f"study {s.id} is already {s.state}")
    s.state, s.finished_at, s.reason = StudyState.cancelled.value, utcnow(), f"cancelled by {actor}"
    audit(session, actor, "study.cancel", f"study:{s.id}", {"n_done": s.n_done}, user_id)
    session.commit()
    return s


_WHERE = re.compile(r"^\s*([A-Za-z_][\w]*)\s*(<=|>=|<|>|=)\s*([-+0-9.eE]+|null)\s*$")


def parse_where(exprs: list[str]) -> list[tuple[str, str, float | None]]:
    """``["J1>1", "J3<=2.5"]`` -> [(column, op, value)]; Invalid naming the bad expression."""
    out = []
    for i, e in enumerate(exprs):
        m = _WHERE.match(e)
        if not m or m.group(1) not in INDEX_COLUMNS:
            raise Invalid(("query", "where", i), f"{e!r}: expected INDEX OP NUMBER with INDEX one of "
                          f"{', '.join(INDEX_COLUMNS)} and OP one of < <= > >= =")
        if m.group(3) == "null":
            if m.group(2) != "=":
                raise Invalid(("query", "where", i), f"{e!r}: only '= null' compares with null")
            out.append((INDEX_COLUMNS[m.group(1)], "=", None))
            continue
        try:
            v = float(m.group(3))
        except ValueError:
            raise Invalid(("query", "where", i), f"{e!r}: {m.group(3)!r} is not a number") from None
        out.append((INDEX_COLUMNS[m.group(1)], m.group(2), v))
    return out


def _filtered(q, study_id: int, status: list[str] | None, group: int | None, where):
    q = q.where(StudyCase.study_id == study_id)
    if status:
        q = q.where(StudyCase.status.in_(status))
    if group is not None:
        q = q.where(StudyCase.group_index == group)
    for col, op, v in where:
        c = getattr(StudyCase, col)
        q = q.where(c.is_(None) if v is None else {"<": c < v, "<=": c <= v, ">": c > v, ">=": c >= v,
                                                   "=": c == v}[op])
    return q


def query_cases(session: Session, study: Study, *, skip: int = 0, limit: int = 100, sort: str = "index",
                order: str = "asc", status: list[str] | None = None, group: int | None = None,
                where: list | None = None):
    """A page of a study's cases (filters, sort by index or any index; nulls last) and the count."""
    where = where or []
    q = _filtered(select(StudyCase), study.id, status, group, where)
    cq = _filtered(select(func.count()).select_from(StudyCase), study.id, status, group, where)
    col = StudyCase.case_index if sort == "index" else getattr(StudyCase, INDEX_COLUMNS[sort])
    direction = asc if order == "asc" else desc
    q = q.order_by(col.is_(None), direction(col), StudyCase.case_index)
    return session.scalars(q.offset(skip).limit(limit)).all(), session.scalar(cq)


def case_public(c: StudyCase, params: bool = False) -> dict:
    d = {"index": c.case_index, "group": c.group_index, "sample": c.sample_index, "status": c.status,
         "reason": c.reason, "varied": c.varied or {}, "violations": c.violations or [],
         "indices": {k: getattr(c, col) for k, col in INDEX_COLUMNS.items()}}
    if params:
        d["params"] = c.params
    return d


def summary(session: Session, study: Study, thresholds: dict[str, float] | None = None) -> dict:
    """The core's ``summarise`` over the stored cases (plus thresholds given in the request)."""
    from rt_engine.core.study import INDEX_NAMES, parse_study, summarise

    spec = dict(study.spec)
    if thresholds:
        bad = [k for k in thresholds if k not in INDEX_NAMES]
        if bad:
            raise Invalid(("query", "threshold"),
                          f"unknown index {bad[0]!r}; choose from {', '.join(INDEX_NAMES)}")
        spec["thresholds"] = {**spec.get("thresholds", {}), **thresholds}
    cols = [StudyCase.group_index, StudyCase.status] + [getattr(StudyCase, c) for c in INDEX_COLUMNS.values()]
    rows = session.execute(select(*cols).where(StudyCase.study_id == study.id)).all()
    names = list(INDEX_COLUMNS)
    results = [{"group": r[0], "status": r[1], "indices": dict(zip(names, r[2:], strict=True))} for r in rows]
    out = summarise(parse_study(spec), results)
    out["state"] = study.state
    return out
