"""Runs made from a study's cases.

- **Signals** (``store_signals``): chosen cases of a finished study (by index, or the worst N by an
  index) are re-simulated in this process with full signals (the core's ``CaseRunner.signals``,
  the batch simulator's path) and stored like a fast run's: an experiment and a completed run on
  the virtual rig with its sample rows (full resolution: the run views map time to rows by the
  run's Ts) and its indices. Before anything is stored the re-simulated indices are compared with
  the case's stored ones (relative 1e-9): a mismatch is refused (409), never stored. A case that
  already has its signals run gets that run back (idempotent).
- **Queued** (``queue_case``): a case as an ordinary paced (or hardware) experiment, through
  ``create_experiment`` (the same checks, envelope included). A paced run's spec has no plant
  parameters: a case whose damper, actuator or building is perturbed (or with a law/realism field
  a run spec cannot set) is refused unless the caller accepts the nominal plant
  (``nominal_plant``), and the run's notes say what was dropped.

Both are linked to their case in ``study_case_runs`` (``GET /studies/{id}/cases/{index}`` lists them).
"""

from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.orm import Session

from backend.core.db import utcnow
from backend.crud.audit import audit
from backend.crud.errors import Conflict, Invalid, NotFound
from backend.crud.samples import store_samples
from backend.crud.studies import _ground_motions, query_cases, record_rows
from backend.models import Experiment, Run, RunIndices, RunState, Study, StudyCase, StudyCaseRun
from backend.models.studies import STUDY_FINAL_STATES

__all__ = ["store_signals", "queue_case", "case_runs", "unexpressed", "run_spec_of", "MAX_SIGNAL_CASES"]

MAX_SIGNAL_CASES = 10      # per request (a 40 s case stores ~15 MB of rows)
CHUNK_ROWS = 4000


def case_runs(session: Session, study_id: int, index: int | None = None) -> list[StudyCaseRun]:
    q = select(StudyCaseRun).where(StudyCaseRun.study_id == study_id)
    if index is not None:
        q = q.where(StudyCaseRun.case_index == index)
    return list(session.scalars(q.order_by(StudyCaseRun.run_id)).all())


def unexpressed(params: dict) -> list[str]:
    """The case parameters a run spec cannot carry (differing from the defaults): the plant's
    (``damper.*``, ``actuator.*``, ``structure.*``) and law/realism fields beyond the spec's keys."""
    from rt_engine.core.control.laws import LawParams
    from rt_engine.core.model.actuator import ActuatorParams
    from rt_engine.core.model.building import StructureParams
    from rt_engine.core.model.damper import BoucWenParams
    from rt_engine.core.params import Realism
    from rt_engine.core.runspec import LAW_KEYS, REALISM_KEYS

    out = []
    for block, cls, allowed in (("damper", BoucWenParams, ()), ("actuator", ActuatorParams, ()),
                                ("structure", StructureParams, ()), ("law", LawParams, LAW_KEYS),
                                ("realism", Realism, REALISM_KEYS)):
        default = cls().to_dict()
        for k, v in (params.get(block) or {}).items():
            if k not in allowed and k in default and v != default[k]:
                out.append(f"{block}.{k}")
    return out


def run_spec_of(study: Study, c: StudyCase) -> dict:
    """The experiment spec (POST /experiments fields) of a stored case: record, scale, controller,
    its TF, the spec's law/realism keys, dt, duration, the base's limits."""
    from rt_engine.core.runspec import LAW_KEYS, REALISM_KEYS

    p = c.params or {}
    spec = {"record": p.get("record"), "scale": p.get("scale"), "controller": p.get("controller"),
            "dt": p.get("dt"), "law": {k: v for k, v in (p.get("law") or {}).items() if k in LAW_KEYS},
            "realism": {k: v for k, v in (p.get("realism") or {}).items() if k in REALISM_KEYS}}
    if p.get("controller_tf") is not None:
        spec["controller_tf"] = p["controller_tf"]
    if p.get("duration") is not None:
        spec["duration"] = p["duration"]
    if study.spec.get("base", {}).get("limits"):
        spec["limits"] = study.spec["base"]["limits"]
    return spec


def _case(session: Session, s: Study, index: int, loc: tuple) -> StudyCase:
    c = session.get(StudyCase, (s.id, index))
    if c is None:
        raise Invalid(loc, f"study {s.id} has no stored case {index}")
    if c.params is None:
        raise Invalid(loc, f"case {index} has no stored parameters")
    return c


def _chosen(session: Session, s: Study, body) -> list[StudyCase]:
    if body.cases is not None:
        return [_case(session, s, i, ("body", "cases", j)) for j, i in enumerate(body.cases)]
    rows, _ = query_cases(session, s, limit=body.worst, sort=body.by, order=body.order,
                          status=["ok", "tripped"])
    return [c for c in rows if getattr(c, _col(body.by)) is not None]


def _col(name: str) -> str:
    from backend.models.studies import INDEX_COLUMNS

    return INDEX_COLUMNS[name]


def store_signals(session: Session, s: Study, body, actor: str, user_id: int | None) -> list[dict]:
    """Re-simulate the chosen cases with full signals and store each as a completed run (module
    docstring); returns ``[{"index", "run_id", "created", "max_rel_diff"}]``."""
    from rt_engine.core.study import CaseRunner, StudyError
    from rt_engine.core.study.run import indices_agree

    if s.state not in STUDY_FINAL_STATES:
        raise Conflict(f"study {s.id} is {s.state}: ask for signals once it has finished")
    cases = _chosen(session, s, body)
    if not cases:
        raise Invalid(("body",), "no stored case with that index to re-run")
    try:
        runner = CaseRunner(s.spec, _ground_motions(record_rows(session, s.spec)))
    except StudyError as exc:
        raise Conflict(f"study {s.id}'s spec no longer loads: {exc}") from None
    existing = {r.case_index: r for r in case_runs(session, s.id) if r.kind == "signals"}
    out, todo = [], []
    for c in cases:
        if c.case_index in existing:
            out.append({"index": c.case_index, "run_id": existing[c.case_index].run_id, "created": False,
                        "max_rel_diff": None})
            continue
        if c.status == "failed":
            raise Invalid(("body", "cases"), f"case {c.case_index} failed ({c.reason}): it has no signals")
        todo.append(c)
    computed = []
    for c in todo:   # simulate all before storing any: a mismatch stores nothing
        case = _as_case(c)
        try:
            rows, ind = runner.signals(case)
        except (ValueError, TypeError, ArithmeticError) as exc:
            raise Conflict(f"case {c.case_index} could not be re-simulated: {exc}") from None
        stored = {k: getattr(c, col) for k, col in _index_columns().items()}
        ok, worst = indices_agree(ind, stored)
        if not ok:
            raise Conflict(f"case {c.case_index}: the re-simulated indices differ from the stored ones "
                           f"(largest relative difference {worst:.3g}); nothing was stored")
        computed.append((c, rows, ind, worst))
    for c, rows, ind, worst in computed:
        run = _store_run(session, s, c, rows, ind, user_id)
        out.append({"index": c.case_index, "run_id": run.id, "created": True, "max_rel_diff": worst})
    if computed:
        audit(session, actor, "study.signals", f"study:{s.id}",
              {"cases": [c.case_index for c, *_ in computed]}, user_id)
        session.commit()
    return sorted(out, key=lambda r: [c.case_index for c in cases].index(r["index"]))


def _index_columns() -> dict:
    from backend.models.studies import INDEX_COLUMNS

    return INDEX_COLUMNS


def _as_case(c: StudyCase):
    from rt_engine.core.study import Case

    p = dict(c.params)
    record, duration = p.pop("record"), p.pop("duration", None)
    return Case(c.case_index, c.group_index, c.sample_index, record, duration, p, c.varied or {})


def _notes(s: Study, c: StudyCase, dropped: list[str], what: str) -> str:
    text = f"{what} of study {s.id} ({s.name or 'unnamed'}), case {c.case_index}."
    if dropped:
        text += (f" The case's {', '.join(dropped)} differ from the nominal plant/law; a run spec cannot "
                 "carry them (they are in the study case's parameters).")
    return text


def _store_run(session: Session, s: Study, c: StudyCase, rows, ind: dict, user_id: int | None) -> Run:
    from rt_engine.core.runspec import RunSpec

    spec = RunSpec.from_dict({**run_spec_of(s, c), "rig": "virtual", "mode": "fast"}).to_dict()
    now = utcnow()
    dropped = unexpressed(c.params)
    exp = Experiment(name=f"study {s.id} case {c.case_index} (signals)"[:200],
                     request={"study_id": s.id, "case_index": c.case_index, "signals": True},
                     created_by=user_id)
    session.add(exp)
    session.flush()
    run = Run(experiment_id=exp.id, state=RunState.completed.value, record=spec["record"],
              controller=spec["controller"], rig="virtual", mode="fast", hardware=False, spec=spec,
              snapshot={"study": {"id": s.id, "case_index": c.case_index, "params": c.params}},
              n_steps=len(rows) - 1, step=len(rows) - 1, progress=1.0, created_by=user_id, created_at=now,
              started_at=now, finished_at=now, notes=_notes(s, c, dropped, "Signals re-simulated"),
              tags=["study", f"study-{s.id}"])
    session.add(run)
    session.flush()
    session.add(RunIndices(run_id=run.id, indices=ind))
    session.add(StudyCaseRun(run_id=run.id, study_id=s.id, case_index=c.case_index, kind="signals"))
    session.commit()
    for k in range(0, len(rows), CHUNK_ROWS):
        store_samples(session, run, k, rows[k:k + CHUNK_ROWS])   # commits; refreshes the counters
        session.refresh(run)
    return run


def queue_case(session: Session, s: Study, index: int, body, actor: str, user_id: int | None):
    """Queue case ``index`` as an ordinary experiment (module docstring); returns (experiment, runs,
    the parameters dropped)."""
    from backend.crud.experiments import create_experiment
    from backend.schemas.experiments import ExperimentCreate

    c = _case(session, s, index, ("path", "index"))
    dropped = unexpressed(c.params)
    if dropped and not body.nominal_plant:
        raise Invalid(("body", "nominal_plant"),
                      f"case {index} varies {', '.join(dropped)}, which a paced run cannot set: send "
                      "nominal_plant: true to run it on the nominal plant anyway")
    spec = run_spec_of(s, c)
    spec.update(rig=body.rig, mode=body.mode)
    try:
        exp_body = ExperimentCreate(**spec, name=f"study {s.id} case {index}"[:200], priority=body.priority)
    except ValueError as exc:   # pydantic: the core refused the spec on this rig/mode
        raise Invalid(("body",), str(exc)[:500]) from None
    exp, runs = create_experiment(session, exp_body, actor, user_id)
    for r in runs:
        r.notes = _notes(s, c, dropped, "Queued from")
        r.tags = ["study", f"study-{s.id}"]
        session.add(StudyCaseRun(run_id=r.id, study_id=s.id, case_index=index, kind="queued"))
    audit(session, actor, "study.case_run", f"study:{s.id}",
          {"case": index, "run_ids": [r.id for r in runs], "dropped": dropped}, user_id)
    session.commit()
    return exp, runs, dropped


def get_case_or_404(session: Session, s: Study, index: int) -> StudyCase:
    c = session.get(StudyCase, (s.id, index))
    if c is None:
        raise NotFound(f"study {s.id} has no stored case {index}")
    return c

