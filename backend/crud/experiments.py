"""Experiments: validate a spec against the lab (records, rigs, designs) and queue its runs; the
pre-run envelope check (the spec predicted on the virtual rig against the rig's effective limits)."""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from backend.crud.audit import audit
from backend.crud.errors import Invalid
from backend.crud.records import record_by_name
from backend.crud.rigs import hard_limits, merged_limits
from backend.models import Design, Experiment, Record, Rig, Run
from backend.schemas.experiments import ExperimentCreate, UploadRef
from rt_engine.core.errors import FieldError
from rt_engine.core.runspec import RunSpec, SpecError, check_size
from rt_engine.core.safety import PEAK_KEYS, Limits, LimitsError, tightest_limits

ALWAYS_KNOWN_RIGS = {"virtual"}   # the in-process simulated rig every engine offers
# the envelope check simulates the whole run (at 0.5 ms, 600 s -- the engine's longest run -- is
# 1.2 M steps, ~200 MB of predicted rows); a spec needing more steps is refused (422)
MAX_CHECK_STEPS = 1_200_000
# predictions hold the GIL (the compiled loop) and up to ~200 MB each: one at a time per process
_PREDICTING = threading.Semaphore(1)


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


def _with_design(session: Session, spec: RunSpec) -> RunSpec:
    """The spec with its saved design's controller (``design_id`` resolved to ``controller_tf``)."""
    if spec.design_id is None:
        return spec
    design = session.get(Design, spec.design_id)
    if design is None:
        raise Invalid(("body", "design_id"), f"no design with id {spec.design_id}")
    if not design.controller_tf:
        raise Invalid(("body", "design_id"), f"design {spec.design_id} has no controller")
    try:
        return spec.replace(controller_tf=design.controller_tf)
    except SpecError as exc:   # a design the core refuses to run (e.g. an improper controller)
        raise Invalid(("body", "design_id"), f"design {spec.design_id}'s controller: {exc}") from None


@dataclass
class PlannedRun:
    """One run an experiment would create: its stored spec and its record's data (plain values,
    so nothing needs the database while it is predicted)."""

    record: str
    controller: str
    spec: dict
    record_dt: float
    record_source: str
    accel_g: bytes


def plan_experiment(session: Session, body: ExperimentCreate) -> tuple[bool, list[PlannedRun]]:
    """Validate a spec (or batch) against the lab and list the runs it makes; writes nothing.

    Returns (whether the rig is hardware, the runs: one, or records x controllers for a batch).
    The spec itself the core has checked (``body.spec``); here: Invalid (422 naming the field) for
    an unknown rig/record/design, or a hardware rig in fast mode.
    """
    spec = body.spec
    hardware = _rig_info(session, spec.rig)
    if hardware and spec.mode != "realtime":
        raise Invalid(("body", "mode"), f"rig {spec.rig!r} is hardware: mode must be 'realtime'")
    spec = _with_design(session, spec)
    records = [body.record]
    controllers = [spec.controller]
    if body.batch is not None:
        records = body.batch.records or records
        controllers = body.batch.controllers or controllers
    planned = []
    for i, rec_ref in enumerate(records):
        loc = ("body", "batch", "records", i) if body.batch and body.batch.records else ("body", "record")
        record = _resolve_record(session, rec_ref, loc)
        try:   # steps and memory capped before anything is allocated (without duration: the record's)
            check_size(spec.dt, spec.duration if spec.duration is not None else (record.npts - 1) * record.dt)
        except SpecError as exc:
            raise Invalid.of(exc) from None
        for ctrl in controllers:
            try:
                run = spec.with_controller(ctrl).replace(record=record.name)
            except SpecError as exc:
                raise Invalid.of(exc) from None
            planned.append(PlannedRun(record.name, ctrl, run.to_dict(), record.dt, record.source,
                                      record.accel_g))
    return hardware, planned


def effective_limits(session: Session, rig: str, spec_limits: dict) -> tuple[dict, dict, list[str]]:
    """(hard limits, effective limits, overrides the engine would refuse) of a run on ``rig``.

    The rig's hard limits (`backend.crud.rigs.hard_limits`) tightened by the lab-set limits and the
    spec's own overrides (`merged_limits`, exactly what the claim hands the engine), with the one
    merge, ``rt_engine.core.safety.tightest_limits``. An override looser than the hard limit is
    refused by the engine at claim time (``Limits.tightened``): each one is returned as a violation
    text, and the hard limit is used.
    """
    hard = hard_limits(session, rig)
    claimed = merged_limits(session, rig, spec_limits)
    try:
        hard_l = Limits.from_dict(hard)
    except LimitsError as exc:
        raise Invalid(("body", "rig"), f"rig {rig!r} advertises inconsistent limits: {exc}") from None
    beyond = []
    for key, value in claimed.items():
        try:
            hard_l.tightened({key: value})
        except LimitsError as exc:
            beyond.append(f"{exc} (the engine refuses such a run)")
    eff = tightest_limits(hard, claimed)
    try:
        Limits.from_dict(eff)
    except LimitsError as exc:
        raise Invalid(("body", "limits"), f"with the lab's and the rig's limits: {exc}") from None
    return hard, eff, beyond


def _finite(v: float) -> float | None:
    return v if math.isfinite(v) else None


def predict_run(run: PlannedRun, rig: str, hardware: bool, hard: dict, limits: dict) -> dict:
    """The envelope check of one run: its prediction on the virtual rig, peaks and violations.

    The engine's own preparation (``rt_engine.core.spec.prepare_run``: the same validation, record
    resampling, step count and effective limits as at claim time), then ``rt_engine.core.spec.predict``
    and ``rt_engine.core.safety.envelope_peaks`` / ``envelope_violations``: the prediction is the run as
    it will go (the law's voltage clamped to the rig's range), the same one the engine's pre-run
    check makes on a hardware rig; on the virtual rig the engine's per-step monitor trips the run
    at the first violation. Blocking (simulates): call it from a worker thread.
    """
    from rt_engine.core.model.ground_motion import GroundMotion
    from rt_engine.core.safety import envelope_peaks, envelope_violations
    from rt_engine.core.spec import RigProfile, predict, prepare_run

    spec = {**run.spec, "limits": limits}
    try:
        record = GroundMotion(run.record, run.record_dt, np.frombuffer(run.accel_g, dtype="<f8"),
                              spec["scale"], run.record_source)
        duration = spec.get("duration") or record.duration
        steps = math.floor(duration / spec["dt"] + 1e-9)
        if steps > MAX_CHECK_STEPS:
            field = "duration" if spec.get("duration") else "dt"
            raise Invalid(("body", field), f"{duration:g} s at dt {spec['dt']:g} s is {steps} steps; the "
                          f"envelope check predicts at most {MAX_CHECK_STEPS} (shorten duration or raise dt)")
        with _PREDICTING:
            prep = prepare_run(spec, RigProfile(rig, False, Limits.from_dict(hard)), record, envelope=False,
                               reference=False)
            signals = predict(prep.params, prep.ag)   # as the run goes: voltage clamped to the rig's range
    except Invalid:
        raise
    except FieldError as exc:   # SpecError, RecordError, ...: located by the core
        raise Invalid.of(exc) from None
    peaks = envelope_peaks(signals)
    violations = envelope_violations(signals, prep.limits)
    return {"record": run.record, "controller": run.controller, "rig": rig, "hardware": hardware,
            "n_steps": prep.n_steps, "limits": prep.limits.to_dict(),
            "peaks": {k: _finite(peaks[k]) for k in PEAK_KEYS}, "violations": violations}


def _verdict(answer: dict, beyond: list[str]) -> dict:
    answer["violations"] = [*beyond, *answer["violations"]]
    answer["ok"] = not answer["violations"]
    answer["queueable"] = answer["ok"] or not answer["hardware"]
    return answer


def _summary(runs: list[dict], rig: str, hardware: bool, limits: dict) -> dict:
    """The answer: for one run, that run's check; for a batch, all of them with a summary on top
    (ok only if every run is, per-key maximum of the peaks, violations prefixed by their run)."""
    if len(runs) == 1:
        return {**runs[0], "runs": runs}
    peaks = {}
    for k in PEAK_KEYS:
        vals = [r["peaks"][k] for r in runs]
        peaks[k] = None if any(v is None for v in vals) else max(vals)
    violations = [f"{r['record']}/{r['controller']}: {v}" for r in runs for v in r["violations"]]
    ok = all(r["ok"] for r in runs)
    return {"ok": ok, "queueable": ok or not hardware, "rig": rig, "hardware": hardware, "record": None,
            "controller": None, "n_steps": sum(r["n_steps"] for r in runs), "limits": limits,
            "peaks": peaks, "violations": violations, "runs": runs}


def check_experiment(session: Session, body: ExperimentCreate) -> dict:
    """The pre-run envelope check of every run ``body`` would queue; stores nothing.

    Blocking (simulates each run): call it from a worker thread (a sync route does).
    """
    hardware, planned = plan_experiment(session, body)
    rig = body.spec.rig
    hard, limits, beyond = effective_limits(session, rig, body.spec.limits)
    session.rollback()   # read-only: give the connection back while simulating
    runs = [_verdict(predict_run(r, rig, hardware, hard, limits), beyond) for r in planned]
    return _summary(runs, rig, hardware, limits)


def refuse_beyond_envelope(session: Session, rig: str, spec_limits: dict, planned: list[PlannedRun]) -> None:
    """The hardware-rig gate of queueing: Invalid (422, nothing stored) if any planned run's
    prediction exceeds the rig's effective limits. Rolls back (nothing is written before it)."""
    hard, limits, beyond = effective_limits(session, rig, spec_limits)
    session.rollback()   # nothing written yet: give the connection back while simulating
    bad = []
    for r in planned:
        v = _verdict(predict_run(r, rig, True, hard, limits), beyond)
        bad += [f"{r.record}/{r.controller}: {x}" if len(planned) > 1 else x for x in v["violations"]]
    if bad:
        raise Invalid(("body", "limits"), f"not queued: on hardware rig {rig!r} the predicted run "
                      f"exceeds the effective limits: {'; '.join(bad)} (POST /api/v1/experiments/check "
                      "shows the prediction)")


def create_experiment(session: Session, body: ExperimentCreate, actor: str, user_id: int | None):
    """Validate and queue: one run, or records x controllers runs for a batch. All or nothing.

    On a hardware rig every run is first checked (`check_experiment`'s prediction): if any would
    exceed the effective limits nothing is stored (Invalid, 422, naming the violated limits).
    """
    hardware, planned = plan_experiment(session, body)
    spec = body.spec
    if hardware:
        refuse_beyond_envelope(session, spec.rig, spec.limits, planned)
    exp = Experiment(name=body.name, request=body.request_json(), created_by=user_id)
    session.add(exp)
    session.flush()
    runs = []
    for p in planned:
        run = Run(experiment_id=exp.id, priority=body.priority, record=p.record, controller=p.controller,
                  rig=spec.rig, mode=spec.mode, hardware=hardware, spec=p.spec, created_by=user_id)
        session.add(run)
        runs.append(run)
    session.flush()
    audit(session, actor, "experiment.create", f"experiment:{exp.id}",
          {"run_ids": [r.id for r in runs]}, user_id)
    session.commit()
    return exp, runs
