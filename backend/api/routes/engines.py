"""Engines as users see them (state, rigs) and admin-issued engine tokens."""

from __future__ import annotations

from fastapi import APIRouter
from sqlalchemy import select

from backend.api.deps import AdminDep, CurrentUser, SessionDep, SettingsDep
from backend.crud.audit import audit
from backend.crud.engines import engine_state
from backend.crud.users import issue_token
from backend.models import Engine, Run, RunState
from backend.schemas.lab import EnginePublic, EnginesPublic, RigPublic
from backend.schemas.users import ApiTokenCreated, ApiTokenPublic, EngineTokenCreate

router = APIRouter(prefix="/engines", tags=["engines"])


@router.get("", response_model=EnginesPublic)
def read_engines(session: SessionDep, settings: SettingsDep, p: CurrentUser):
    engines = session.scalars(select(Engine).order_by(Engine.id)).all()
    q = select(Run.engine_id, Run.id).where(Run.state == RunState.running.value)
    running = dict(session.execute(q).all())
    data = [EnginePublic(id=e.id, name=e.name, state=engine_state(e, settings.ENGINE_HEARTBEAT_TIMEOUT),
                         registered_at=e.registered_at, last_seen=e.last_seen,
                         rigs=[RigPublic.model_validate(r) for r in e.rigs], run_id=running.get(e.id))
            for e in engines]
    return EnginesPublic(data=data, count=len(data))


@router.post("/tokens", response_model=ApiTokenCreated, status_code=201)
def create_engine_token(session: SessionDep, p: AdminDep, body: EngineTokenCreate):
    """A token for one more engine (it reaches only the engine API); shown once. It is bound to
    one engine: ``engine_name``, or the name it first registers."""
    row, plain = issue_token(session, kind="engine", name=body.name, expires_minutes=body.expires_minutes,
                             engine_name=body.engine_name)
    audit(session, p.actor, "engine-token.create", f"token:{row.id}",
          {"name": body.name, "engine_name": body.engine_name}, p.user_id)
    session.commit()
    return ApiTokenCreated(**ApiTokenPublic.model_validate(row).model_dump(), token=plain)
