"""Re-run (clone) a run: the same stored spec queued as a new run of a new experiment, through the
same checks POST /experiments makes (a hardware run: the envelope prediction)."""

from __future__ import annotations

from sqlalchemy.orm import Session

from backend.crud.audit import audit
from backend.crud.errors import Invalid
from backend.crud.experiments import PlannedRun, _rig_info, refuse_beyond_envelope
from backend.crud.records import record_by_name
from backend.crud.rigs import validate_limits
from backend.crud.runs import get_run
from backend.models import Experiment, Run
from rt_engine.core.runspec import RunSpec, SpecError

MAX_NAME = 200


def rerun_name(run: Run) -> str:
    name = f"rerun of #{run.id}" + (f" ({run.experiment_name})" if run.experiment_name else "")
    return name if len(name) <= MAX_NAME else name[: MAX_NAME - 1] + "…"


def rerun(session: Session, run_id: int, actor: str, user_id: int | None, name: str | None = None,
          priority: int = 0) -> tuple[Experiment, Run]:
    """Queue run ``run_id``'s spec again, unchanged (so a virtual fast run reproduces bit for bit).

    The lab may have changed since: the rig must still be known (and, if it is hardware now, the
    run must be realtime and its prediction inside the effective limits), the record must still
    exist and the core must still accept the parameters. Invalid (422) otherwise, nothing stored.
    """
    src = get_run(session, run_id)
    spec = dict(src.spec)
    hardware = _rig_info(session, src.rig)
    if hardware and src.mode != "realtime":
        raise Invalid(("body", "mode"), f"rig {src.rig!r} is hardware: run {run_id} was {src.mode!r}, "
                      "a hardware run must be 'realtime' (use Edit and queue)")
    spec_limits = validate_limits(dict(spec.get("limits") or {}))
    record = record_by_name(session, src.record)
    if record is None:
        raise Invalid(("body", "record"), f"record {src.record!r} of run {run_id} no longer exists")
    try:   # the core still accepts it (the stored spec is the core's own JSON form)
        RunSpec.from_dict(spec)
    except SpecError as exc:
        raise Invalid.of(exc) from None
    planned = PlannedRun(record.name, src.controller, spec, record.dt, record.source, record.accel_g)
    exp_name = name or rerun_name(src)
    src_id, rig, mode, controller = src.id, src.rig, src.mode, src.controller
    if hardware:
        refuse_beyond_envelope(session, rig, spec_limits, [planned])
    exp = Experiment(name=exp_name, request={"rerun_of": src_id, "priority": priority, "spec": spec},
                     created_by=user_id)
    session.add(exp)
    session.flush()
    run = Run(experiment_id=exp.id, priority=priority, record=record.name, controller=controller, rig=rig,
              mode=mode, hardware=hardware, spec=spec, created_by=user_id)
    session.add(run)
    session.flush()
    audit(session, actor, "run.rerun", f"run:{src_id}", {"experiment_id": exp.id, "run_id": run.id}, user_id)
    session.commit()
    session.refresh(run)
    return exp, run
