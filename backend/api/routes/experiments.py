"""Experiments: a validated spec becomes one queued run, a batch becomes a group of them."""

from __future__ import annotations

from fastapi import APIRouter
from sqlalchemy import select

from backend.api.deps import CurrentUser, IdPath, OperatorDep, SessionDep
from backend.crud.annotations import annotate
from backend.crud.errors import NotFound
from backend.crud.experiments import check_experiment, create_experiment
from backend.models import Experiment, Run
from backend.schemas.common import NotesTagsPatch
from backend.schemas.experiments import ExperimentCheck, ExperimentCreate, ExperimentPublic

router = APIRouter(prefix="/experiments", tags=["experiments"])


# Both routes are sync: FastAPI runs them in its threadpool, so the predictions they make (the
# envelope check simulates every run) happen off the event loop.
@router.post("", response_model=ExperimentPublic, status_code=201)
def create(session: SessionDep, p: OperatorDep, body: ExperimentCreate):
    """Queue the spec's run (a batch: records x controllers runs). On a hardware rig a run whose
    predicted response exceeds the effective limits is refused (422, nothing stored)."""
    exp, runs = create_experiment(session, body, p.actor, p.user_id)
    return _public(session, exp)


@router.post("/check", response_model=ExperimentCheck)
def check(session: SessionDep, p: CurrentUser, body: ExperimentCreate):
    """Pre-run envelope check of the spec POST /experiments would queue: every run predicted on
    the virtual rig against the rig's effective limits (hard, lab, spec: the tightest). Stores
    nothing; needs viewer."""
    return check_experiment(session, body)


@router.get("/{experiment_id}", response_model=ExperimentPublic)
def read(session: SessionDep, p: CurrentUser, experiment_id: IdPath):
    exp = session.get(Experiment, experiment_id)
    if exp is None:
        raise NotFound(f"experiment {experiment_id} not found")
    return _public(session, exp)


@router.patch("/{experiment_id}", response_model=ExperimentPublic)
def patch(session: SessionDep, p: CurrentUser, experiment_id: IdPath, body: NotesTagsPatch):
    """Edit an experiment's notes and/or tags (operator, admin, or its submitter); audited."""
    return _public(session, annotate(session, "experiment", experiment_id, body.notes, body.tags, p))


def _public(session, exp: Experiment) -> ExperimentPublic:
    ids = session.scalars(select(Run.id).where(Run.experiment_id == exp.id).order_by(Run.id)).all()
    return ExperimentPublic(id=exp.id, name=exp.name, run_ids=list(ids), notes=exp.notes or "",
                            tags=list(exp.tags or []))
