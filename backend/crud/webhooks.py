"""Webhooks: a user's own CRUD, and which webhooks a run's event goes to (docs/notices.md)."""

from __future__ import annotations

import secrets

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from backend.core.db import utcnow
from backend.crud.audit import audit
from backend.crud.errors import NotFound
from backend.models import Run, Webhook

__all__ = ["create_webhook", "list_webhooks", "get_webhook", "update_webhook", "delete_webhook",
           "targets", "record_delivery"]


def create_webhook(session: Session, user_id: int, body, actor: str) -> Webhook:
    hook = Webhook(user_id=user_id, name=body.name, url=body.url, events=sorted(set(body.events)),
                   scope=body.scope, active=body.active, secret=body.secret or secrets.token_urlsafe(32),
                   n_delivered=0, n_failed=0)
    session.add(hook)
    session.flush()
    audit(session, actor, "webhook.create", f"webhook:{hook.id}", {"url": hook.url, "events": hook.events},
          user_id)
    session.commit()
    session.refresh(hook)
    return hook


def list_webhooks(session: Session, user_id: int) -> tuple[list[Webhook], int]:
    q = select(Webhook).where(Webhook.user_id == user_id)
    rows = session.scalars(q.order_by(Webhook.id)).all()
    return list(rows), session.scalar(select(func.count()).select_from(q.subquery()))


def get_webhook(session: Session, user_id: int, hook_id: int) -> Webhook:
    """The user's own webhook (another user's is as absent as a missing one: 404)."""
    hook = session.get(Webhook, hook_id)
    if hook is None or hook.user_id != user_id:
        raise NotFound(f"webhook {hook_id} not found")
    return hook


def update_webhook(session: Session, user_id: int, hook_id: int, body, actor: str) -> Webhook:
    hook = get_webhook(session, user_id, hook_id)
    changes = body.model_dump(exclude_unset=True, exclude_none=True)
    if "events" in changes:
        changes["events"] = sorted(set(changes["events"]))
    for k, v in changes.items():
        setattr(hook, k, v)
    audit(session, actor, "webhook.update", f"webhook:{hook.id}",
          {k: v for k, v in changes.items() if k != "secret"} | ({"secret": "changed"} if "secret" in changes
                                                                  else {}), user_id)
    session.commit()
    session.refresh(hook)
    return hook


def delete_webhook(session: Session, user_id: int, hook_id: int, actor: str) -> None:
    hook = get_webhook(session, user_id, hook_id)
    session.delete(hook)
    audit(session, actor, "webhook.delete", f"webhook:{hook_id}", {}, user_id)
    session.commit()


def targets(session: Session, run: Run, event: str) -> list[Webhook]:
    """The active webhooks subscribed to ``event`` that cover ``run`` (own: queued by its user)."""
    hooks = session.scalars(select(Webhook).where(Webhook.active.is_(True))).all()
    return [h for h in hooks if event in (h.events or [])
            and (h.scope == "all" or (run.created_by is not None and h.user_id == run.created_by))]


def record_delivery(session: Session, hook_id: int, status: int | None, error: str | None, ok: bool) -> None:
    """The outcome of one delivery (after its retries), on the webhook's row."""
    hook = session.get(Webhook, hook_id)
    if hook is None:
        return
    hook.last_attempt_at, hook.last_status = utcnow(), status
    hook.last_error = error[:500] if error else None
    if ok:
        hook.n_delivered += 1
    else:
        hook.n_failed += 1
    session.commit()
