"""Experiments: a validated spec becomes one queued run, a batch becomes a group of them."""

from __future__ import annotations

from fastapi import APIRouter
from sqlalchemy import select

from backend.api.deps import CurrentUser, IdPath, OperatorDep, SessionDep
from backend.crud.errors import NotFound
from backend.crud.experiments import create_experiment
from backend.models import Experiment, Run
from backend.schemas.experiments import ExperimentCreate, ExperimentPublic

router = APIRouter(prefix="/experiments", tags=["experiments"])


@router.post("", response_model=ExperimentPublic, status_code=201)
def create(session: SessionDep, p: OperatorDep, body: ExperimentCreate):
    exp, runs = create_experiment(session, body, p.actor, p.user_id)
    return ExperimentPublic(id=exp.id, name=exp.name, run_ids=[r.id for r in runs])


@router.get("/{experiment_id}", response_model=ExperimentPublic)
def read(session: SessionDep, p: CurrentUser, experiment_id: IdPath):
    exp = session.get(Experiment, experiment_id)
    if exp is None:
        raise NotFound(f"experiment {experiment_id} not found")
    ids = session.scalars(select(Run.id).where(Run.experiment_id == exp.id).order_by(Run.id)).all()
    return ExperimentPublic(id=exp.id, name=exp.name, run_ids=list(ids))
