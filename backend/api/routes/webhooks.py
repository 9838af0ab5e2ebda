"""Webhooks: each user's own notices of run finish / trip / e-stop (docs/notices.md).

A webhook is visible to and changed by its owner only (another user's id answers 404). The
signature key is shown once, in the answer to POST (or set by the user)."""

from __future__ import annotations

from fastapi import APIRouter, Request, Response

from backend.api.deps import CurrentUser, IdPath, SessionDep
from backend.crud import webhooks as crud
from backend.crud.errors import Forbidden
from backend.schemas.webhooks import (
    WebhookCreate,
    WebhookCreated,
    WebhookPatch,
    WebhookPublic,
    WebhooksPublic,
)

router = APIRouter(prefix="/webhooks", tags=["webhooks"])


def _user_id(p) -> int:
    if p.user is None:
        raise Forbidden("webhooks belong to users, not engine tokens")
    return p.user.id


@router.post("", response_model=WebhookCreated, status_code=201)
def create(session: SessionDep, p: CurrentUser, body: WebhookCreate):
    """Register a URL; the answer carries the secret that signs every delivery (shown once)."""
    hook = crud.create_webhook(session, _user_id(p), body, p.actor)
    public = WebhookPublic.model_validate(hook).model_dump()
    return WebhookCreated.model_validate({**public, "secret": hook.secret})


@router.get("", response_model=WebhooksPublic)
def read_all(session: SessionDep, p: CurrentUser):
    rows, count = crud.list_webhooks(session, _user_id(p))
    return WebhooksPublic(data=[WebhookPublic.model_validate(h) for h in rows], count=count)


@router.get("/{hook_id}", response_model=WebhookPublic)
def read(session: SessionDep, p: CurrentUser, hook_id: IdPath):
    return crud.get_webhook(session, _user_id(p), hook_id)


@router.patch("/{hook_id}", response_model=WebhookPublic)
def update(session: SessionDep, p: CurrentUser, hook_id: IdPath, body: WebhookPatch):
    return crud.update_webhook(session, _user_id(p), hook_id, body, p.actor)


@router.delete("/{hook_id}", status_code=204, response_class=Response)
def delete(session: SessionDep, p: CurrentUser, hook_id: IdPath):
    crud.delete_webhook(session, _user_id(p), hook_id, p.actor)
    return Response(status_code=204)


@router.post("/{hook_id}/test", status_code=202)
def test(request: Request, session: SessionDep, p: CurrentUser, hook_id: IdPath):
    """Send a signed ``ping`` event now (delivered in the background, with the usual retries)."""
    hook = crud.get_webhook(session, _user_id(p), hook_id)
    request.app.state.notifier.ping(hook.id)
    return {"detail": f"ping queued for webhook {hook.id}"}
