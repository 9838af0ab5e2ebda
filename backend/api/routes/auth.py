"""Login: username + password -> bearer token (the browser uses the same mechanism)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Form, HTTPException, Request, status

from backend.api.deps import CurrentUser, SessionDep, SettingsDep
from backend.crud.audit import audit
from backend.crud.users import authenticate_why, issue_token
from backend.schemas.common import ErrorBody
from backend.schemas.users import TokenPublic, UserPublic

router = APIRouter(prefix="/auth", tags=["auth"])


@router.post("/token", response_model=TokenPublic,
             responses={401: {"model": ErrorBody, "description": "wrong username or password"},
                        429: {"model": ErrorBody, "description": "too many failed logins for this user "
                                                                 "or from this address (Retry-After)"}})
def login(request: Request, session: SessionDep, settings: SettingsDep,
          username: Annotated[str, Form(min_length=1, max_length=64)],
          password: Annotated[str, Form(min_length=1, max_length=200)]) -> TokenPublic:
    """OAuth2 password flow (form fields ``username``, ``password``). Failed logins are limited
    per user name and per client address (``LOGIN_MAX_FAILURES_PER_*`` in
    ``LOGIN_FAILURE_WINDOW_S``): 429 with Retry-After beyond them, whatever the password."""
    throttle = request.app.state.login_throttle
    user_key, addr_key = f"user:{username}", f"addr:{request.client.host if request.client else '?'}"
    for key, limit, who in ((user_key, settings.LOGIN_MAX_FAILURES_PER_USER, f"user {username!r}"),
                            (addr_key, settings.LOGIN_MAX_FAILURES_PER_ADDRESS, "this address")):
        wait = throttle.retry_after(key, limit)
        if wait is not None:
            raise HTTPException(status.HTTP_429_TOO_MANY_REQUESTS,
                                f"too many failed logins for {who}: try again in {wait} s",
                                headers={"Retry-After": str(wait)})
    user, why = authenticate_why(session, username, password, settings.SCRYPT_N)
    if user is None:
        throttle.fail(user_key, addr_key)
        # audited (never the password): the name tried, why, the client address
        audit(session, f"anonymous@{request.client.host if request.client else '?'}", "auth.login_failed",
              f"username:{username}"[:100], {"username": username, "reason": why,
                                             "client": request.client.host if request.client else None})
        session.commit()
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, "wrong username or password",
                            headers={"WWW-Authenticate": "Bearer"})
    throttle.reset(user_key)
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
