"""Users and their API tokens (admin)."""

from __future__ import annotations

from typing import Literal

from fastapi import APIRouter, Query

from backend.api.deps import AdminDep, IdPath, SessionDep, SettingsDep
from backend.crud.audit import audit
from backend.crud.errors import NotFound
from backend.crud.users import create_user, get_user, issue_token, list_tokens, list_users, set_password
from backend.models import ApiToken
from backend.schemas.users import (
    ApiTokenCreate,
    ApiTokenCreated,
    ApiTokenPublic,
    ApiTokensPublic,
    PasswordReset,
    PasswordResetDone,
    UserCreate,
    UserPublic,
    UsersPublic,
    UserUpdate,
)

router = APIRouter(tags=["users"])


@router.get("/users", response_model=UsersPublic)
def read_users(session: SessionDep, p: AdminDep, skip: int = Query(0, ge=0, le=10**9),
               limit: int = Query(100, ge=1, le=1000)):
    rows, count = list_users(session, skip, limit)
    return UsersPublic(data=[UserPublic.model_validate(r) for r in rows], count=count)


@router.post("/users", response_model=UserPublic, status_code=201)
def create(session: SessionDep, settings: SettingsDep, p: AdminDep, body: UserCreate):
    user = create_user(session, body.username, body.password, body.role, body.full_name, settings.SCRYPT_N)
    audit(session, p.actor, "user.create", f"user:{user.id}", {"username": user.username, "role": user.role},
          p.user_id)
    session.commit()
    return user


@router.get("/users/{user_id}", response_model=UserPublic)
def read_user(session: SessionDep, p: AdminDep, user_id: IdPath):
    return get_user(session, user_id)


@router.patch("/users/{user_id}", response_model=UserPublic)
def update_user(session: SessionDep, settings: SettingsDep, p: AdminDep, user_id: IdPath, body: UserUpdate):
    user = get_user(session, user_id)
    changes = body.model_dump(exclude_unset=True)
    detail = {k: v for k, v in changes.items() if k != "password"}
    if changes.get("password") is not None:
        detail["sessions_revoked"] = set_password(session, user, changes.pop("password"), settings.SCRYPT_N)
        detail["password"] = "changed"   # never the password itself
    for k, v in changes.items():
        if v is not None:
            setattr(user, k, v)
    audit(session, p.actor, "user.update", f"user:{user.id}", detail, p.user_id)
    session.commit()
    return user


@router.post("/users/{user_id}/password", response_model=PasswordResetDone)
def reset_password(session: SessionDep, settings: SettingsDep, p: AdminDep, user_id: IdPath,
                   body: PasswordReset):
    """An admin sets a user's password (the user forgot it). The user's sign-in sessions are signed
    out; their automation tokens keep working. Audited as ``user.password_reset``."""
    user = get_user(session, user_id)
    n = set_password(session, user, body.password, settings.SCRYPT_N)
    audit(session, p.actor, "user.password_reset", f"user:{user.id}",
          {"username": user.username, "sessions_revoked": n}, p.user_id)
    session.commit()
    return PasswordResetDone(user_id=user.id, sessions_revoked=n)


@router.get("/tokens", response_model=ApiTokensPublic)
def read_tokens(session: SessionDep, p: AdminDep, user_id: int | None = Query(None, ge=1, le=2**31 - 1),
                kind: Literal["user", "engine"] | None = Query(None), include_revoked: bool = Query(False),
                skip: int = Query(0, ge=0, le=10**9), limit: int = Query(100, ge=1, le=1000)):
    """API tokens (id, owner, name, scopes, expiry; never the secret), newest first, to revoke one."""
    rows, count = list_tokens(session, user_id=user_id, kind=kind, include_revoked=include_revoked,
                              skip=skip, limit=limit)
    return ApiTokensPublic(data=[ApiTokenPublic.model_validate(r) for r in rows], count=count)


@router.post("/users/{user_id}/tokens", response_model=ApiTokenCreated, status_code=201)
def create_user_token(session: SessionDep, p: AdminDep, user_id: IdPath, body: ApiTokenCreate):
    """An API token for automation (shown once), limited to the user's role and ``scopes``."""
    user = get_user(session, user_id)
    row, plain = issue_token(session, kind="user", user=user, name=body.name, scopes=body.scopes,
                             expires_minutes=body.expires_minutes)
    audit(session, p.actor, "token.create", f"token:{row.id}", {"user_id": user.id, "scopes": row.scopes},
          p.user_id)
    session.commit()
    return ApiTokenCreated(**ApiTokenPublic.model_validate(row).model_dump(), token=plain)


@router.delete("/tokens/{token_id}", response_model=ApiTokenPublic)
def revoke_token(session: SessionDep, p: AdminDep, token_id: IdPath):
    row = session.get(ApiToken, token_id)
    if row is None:
        raise NotFound(f"token {token_id} not found")
    row.revoked = True
    audit(session, p.actor, "token.revoke", f"token:{row.id}", {}, p.user_id)
    session.commit()
    return row
