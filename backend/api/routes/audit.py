"""The audit log (admin)."""

from __future__ import annotations

from fastapi import APIRouter, Query

from backend.api.deps import AdminDep, SessionDep
from backend.crud.audit import list_audit
from backend.schemas.users import AuditPublic, AuditsPublic

router = APIRouter(prefix="/audit", tags=["audit"])


@router.get("", response_model=AuditsPublic)
def read_audit(session: SessionDep, p: AdminDep, skip: int = Query(0, ge=0, le=10**9),
               limit: int = Query(100, ge=1, le=1000), action: str | None = Query(None, max_length=64)):
    rows, count = list_audit(session, skip, limit, action)
    return AuditsPublic(data=[AuditPublic.model_validate(r) for r in rows], count=count)
