"""Users and their API tokens (admin)."""

from __future__ import annotations

from fastapi import APIRouter, Query

from backend.api.deps import AdminDep, IdPath, SessionDep, SettingsDep
from backend.core.security import hash_password
from backend.crud.audit import audit
from backend.crud.errors import NotFound
from backend.crud.users import create_user, get_user, issue_token, list_users
from backend.models import ApiToken
from backend.schemas.users import (
    ApiTokenCreate,
    ApiTokenCreated,
    ApiTokenPublic,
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
    if changes.get("password") is not None:
        user.hashed_password = hash_password(changes.pop("password"), n=settings.SCRYPT_N)
    for k, v in changes.items():
        if v is not None:
            setattr(user, k, v)
    audit(session, p.actor, "user.update", f"user:{user.id}", {k: v for k, v in changes.items()}, p.user_id)
    session.commit()
    return user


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
