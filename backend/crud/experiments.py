"""Experiments: validate a spec against the lab (records, rigs, designs) and queue its runs."""

from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.orm import Session

from backend.crud.audit import audit
from backend.crud.errors import Invalid
from backend.crud.records import record_by_name
from backend.models import Design, Experiment, Record, Rig, Run
from backend.schemas.experiments import ExperimentCreate, ExperimentSpec, UploadRef, tf_to_json

ALWAYS_KNOWN_RIGS = {"virtual"}   # the in-process simulated rig every engine offers


def _resolve_record(session: Session, ref, loc: tuple) -> Record:
    if isinstance(ref, UploadRef):
        row = session.get(Record, ref.upload_id)
        if row is None:
            raise Invalid(loc + ("upload_id",), f"no uploaded record with id {ref.upload_id}")
        return row
    row = record_by_name(session, ref)
    if row is None:
        raise Invalid(loc, f"unknown record {ref!r} (neither built-in nor uploaded; see GET /api/v1/records)")
    return row


def _rig_info(session: Session, rig: str) -> bool:
    """Whether the rig is hardware; Invalid if no engine ever offered it."""
    rows = session.scalars(select(Rig).where(Rig.name == rig)).all()
    if not rows and rig not in ALWAYS_KNOWN_RIGS:
        known = sorted(set(session.scalars(select(Rig.name))) | ALWAYS_KNOWN_RIGS)
        raise Invalid(("body", "rig"), f"unknown rig {rig!r}; known: {', '.join(known)}")
    return any(r.hardware for r in rows)


def normalise_spec(session: Session, spec: ExperimentSpec, record: Record) -> dict:
    """The stored run spec (contracts.md §2): record by name, controller_tf resolved, defaults filled."""
    d = spec.model_dump(mode="json", exclude={"name", "priority", "batch"})
    d["record"] = record.name
    if spec.design_id is not None:
        design = session.get(Design, spec.design_id)
        if design is None:
            raise Invalid(("body", "design_id"), f"no design with id {spec.design_id}")
        if not design.controller_tf:
            raise Invalid(("body", "design_id"), f"design {spec.design_id} has no controller")
        d["controller_tf"] = tf_to_json(design.controller_tf)
    else:
        d["controller_tf"] = tf_to_json(spec.controller_tf)
    check_params(d)
    return d


def check_params(d: dict) -> None:
    """The core's own parameter checks (e.g. dt against the RK4 stability limit), as a 422."""
    try:
        from rt_engine.params import SimulationParams
    except ImportError:   # the core is not installed: the schema checks stand alone
        return
    try:
        SimulationParams(dt=d["dt"], controller=d["controller"], scale=d["scale"], law=dict(d["law"]),
                         controller_tf=d["controller_tf"], realism=dict(d["realism"]))
    except (ValueError, TypeError) as exc:
        msg = str(exc)
        field = msg.split(":", 1)[0].strip()
        ok = field and all(part.isidentifier() for part in field.split("."))
        loc = ("body", *field.split(".")) if ok else ("body",)
        raise Invalid(loc, msg.split(":", 1)[1].strip() if ok and ":" in msg else msg) from None


def create_experiment(session: Session, body: ExperimentCreate, actor: str, user_id: int | None):
    """Validate and queue: one run, or records x controllers runs for a batch. All or nothing."""
    hardware = _rig_info(session, body.rig)
    if hardware and body.mode != "realtime":
        raise Invalid(("body", "mode"), f"rig {body.rig!r} is hardware: mode must be 'realtime'")
    records = [body.record]
    controllers = [body.controller]
    if body.batch is not None:
        records = body.batch.records or records
        controllers = body.batch.controllers or controllers
    exp = Experiment(name=body.name, request=body.model_dump(mode="json"), created_by=user_id)
    session.add(exp)
    session.flush()
    runs = []
    for i, rec_ref in enumerate(records):
        loc = ("body", "batch", "records", i) if body.batch and body.batch.records else ("body", "record")
        record = _resolve_record(session, rec_ref, loc)
        for ctrl in controllers:
            spec = body.model_copy(update={"controller": ctrl})
            if (spec.controller_tf is not None or spec.design_id is not None) and not ctrl.endswith("qft"):
                spec = spec.model_copy(update={"controller_tf": None, "design_id": None})
            d = normalise_spec(session, spec, record)
            run = Run(experiment_id=exp.id, priority=body.priority, record=record.name, controller=ctrl,
                      rig=body.rig, mode=body.mode, hardware=hardware, spec=d, created_by=user_id)
            session.add(run)
            runs.append(run)
    session.flush()
    audit(session, actor, "experiment.create", f"experiment:{exp.id}",
          {"run_ids": [r.id for r in runs]}, user_id)
    session.commit()
    return exp, runs
