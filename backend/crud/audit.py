"""The audit log: every mutation, who, what, when (written in the mutation's transaction)."""

from __future__ import annotations

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from backend.models import AuditEntry


def audit(session: Session, actor: str, action: str, target: str = "", detail: dict | None = None,
          user_id: int | None = None) -> None:
    session.add(AuditEntry(actor=actor, user_id=user_id, action=action, target=target, detail=detail or {}))


def list_audit(session: Session, skip: int = 0, limit: int = 100, action: str | None = None):
    q = select(AuditEntry)
    cq = select(func.count()).select_from(AuditEntry)
    if action:
        q, cq = q.where(AuditEntry.action == action), cq.where(AuditEntry.action == action)
    rows = session.scalars(q.order_by(AuditEntry.id.desc()).offset(skip).limit(limit)).all()
    return rows, session.scalar(cq)
