"""Login: username + password -> bearer token (the browser uses the same mechanism)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Form, HTTPException, status

from backend.api.deps import CurrentUser, SessionDep, SettingsDep
from backend.crud.audit import audit
from backend.crud.users import authenticate, issue_token
from backend.schemas.users import TokenPublic, UserPublic

router = APIRouter(prefix="/auth", tags=["auth"])


@router.post("/token", response_model=TokenPublic)
def login(session: SessionDep, settings: SettingsDep,
          username: Annotated[str, Form(min_length=1, max_length=64)],
          password: Annotated[str, Form(min_length=1, max_length=200)]) -> TokenPublic:
    """OAuth2 password flow (form fields ``username``, ``password``)."""
    user = authenticate(session, username, password)
    if user is None:
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, "wrong username or password",
                            headers={"WWW-Authenticate": "Bearer"})
    row, plain = issue_token(session, kind="user", user=user, name="login",
                             expires_minutes=settings.ACCESS_TOKEN_EXPIRE_MINUTES)
    audit(session, f"user:{user.username}", "auth.login", f"user:{user.id}", {}, user.id)
    session.commit()
    return TokenPublic(access_token=plain, expires_at=row.expires_at, scopes=row.scopes.split())


@router.get("/me", response_model=UserPublic)
def me(p: CurrentUser):
    return p.user


@router.post("/logout", status_code=204)
def logout(session: SessionDep, p: CurrentUser) -> None:
    """Revoke the token used for this call."""
    tok = session.merge(p.token)
    tok.revoked = True
    audit(session, p.actor, "auth.logout", f"token:{tok.id}", {}, p.user_id)
    session.commit()
