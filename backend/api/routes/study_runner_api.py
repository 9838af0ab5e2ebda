"""The study-runner API (engine tokens): claim a study, report case results, heartbeat, finish."""

from __future__ import annotations

import numpy as np
from fastapi import APIRouter, Request, Response

from backend.api.deps import EngineDep, IdPath, SessionDep, SettingsDep
from backend.crud import study_runs as crud
from backend.crud.studies import record_rows
from backend.crud.studies_live import publish
from backend.schemas.lab import ClaimRecord
from backend.schemas.studies import (
    StudyClaim,
    StudyClaimAnswer,
    StudyFinish,
    StudyHeartbeat,
    StudyResults,
    StudyResultsAnswer,
    StudyStopAnswer,
)

router = APIRouter(prefix="/engine/studies", tags=["study runner"])


@router.post("/claim", response_model=StudyClaimAnswer, responses={204: {"description": "nothing to run"}})
def claim(session: SessionDep, settings: SettingsDep, p: EngineDep, body: StudyClaim):
    """The next study for this runner (its own after a restart, a stale one, else the oldest
    queued), with its records and the cases already stored."""
    s = crud.claim(session, body.runner, p.token.id, f"study-runner:{body.runner}",
                   stale_after_s=settings.STUDY_RUNNER_TIMEOUT)
    if s is None:
        return Response(status_code=204)
    records = {r.name: ClaimRecord(name=r.name, dt=r.dt,
                                   accel_g=np.frombuffer(r.accel_g, dtype="<f8").tolist())
               for r in record_rows(session, s.spec)}
    return StudyClaimAnswer(study_id=s.id, spec=s.spec, records=records,
                            done=crud.done_indices(session, s.id))


@router.post("/{study_id}/cases", response_model=StudyResultsAnswer)
def results(request: Request, session: SessionDep, p: EngineDep, study_id: IdPath, body: StudyResults):
    """Store case results (idempotent by case index); the answer says whether to stop."""
    s = crud.own_study(session, study_id, body.runner, p.token.id)
    stored, n_done, stop, reason = crud.store_results(session, s, body.runner, body.results, body.cases_per_s)
    publish(request.app, s)
    return StudyResultsAnswer(stored=stored, n_done=n_done, stop=stop, reason=reason)


@router.post("/{study_id}/heartbeat", response_model=StudyStopAnswer)
def heartbeat(request: Request, session: SessionDep, p: EngineDep, study_id: IdPath, body: StudyHeartbeat):
    s = crud.own_study(session, study_id, body.runner, p.token.id)
    stop, reason = crud.heartbeat(session, s, body.runner, body.cases_per_s)
    publish(request.app, s)
    return StudyStopAnswer(stop=stop, reason=reason)


@router.post("/{study_id}/finish")
def finish(request: Request, session: SessionDep, p: EngineDep, study_id: IdPath, body: StudyFinish):
    s = crud.own_study(session, study_id, body.runner, p.token.id)
    s = crud.finish(session, s, body.runner, body.state, body.reason, f"study-runner:{body.runner}")
    publish(request.app, s)
    return {"state": s.state}
