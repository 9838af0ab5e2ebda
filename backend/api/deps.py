"""Typed dependencies: the DB session, who is calling, role checks, the engine principal."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, HTTPException, Path, Request, status
from fastapi.security import OAuth2PasswordBearer
from sqlalchemy.orm import Session

from backend.core.config import Settings
from backend.crud.users import Principal, resolve_token
from backend.live import LiveHub
from backend.models import Role

MAX_ID = 2**31 - 1   # ids are 32-bit INTEGER columns
IdPath = Annotated[int, Path(ge=1, le=MAX_ID)]
oauth2 = OAuth2PasswordBearer(tokenUrl="/api/v1/auth/token", auto_error=False)
ROLE_SCOPE = {"viewer": "read", "operator": "operate", "admin": "admin"}


def get_db(request: Request) -> Iterator[Session]:
    session = request.app.state.sessionmaker()
    try:
        yield session
    except Exception:
        session.rollback()
        raise
    finally:
        session.close()


def get_settings(request: Request) -> Settings:
    return request.app.state.settings


def get_hub(request: Request) -> LiveHub:
    return request.app.state.hub


SessionDep = Annotated[Session, Depends(get_db)]
SettingsDep = Annotated[Settings, Depends(get_settings)]
HubDep = Annotated[LiveHub, Depends(get_hub)]
TokenDep = Annotated[str | None, Depends(oauth2)]


def _unauthorized(msg: str) -> HTTPException:
    return HTTPException(status.HTTP_401_UNAUTHORIZED, msg, headers={"WWW-Authenticate": "Bearer"})


def get_principal(session: SessionDep, token: TokenDep) -> Principal:
    if not token:
        raise _unauthorized("not authenticated: send 'Authorization: Bearer <token>'")
    p = resolve_token(session, token)
    if p is None:
        raise _unauthorized("invalid, expired or revoked token")
    return p


def require_role(role: str):
    """A dependency admitting user tokens whose user has at least ``role`` and whose scopes allow it."""

    def dep(p: Annotated[Principal, Depends(get_principal)]) -> Principal:
        if p.kind != "user":
            raise HTTPException(status.HTTP_403_FORBIDDEN, "engine tokens only reach the engine API")
        if Role[p.user.role] < Role[role] or ROLE_SCOPE[role] not in p.scopes:
            lack = "" if ROLE_SCOPE[role] in p.scopes else f", token lacks scope {ROLE_SCOPE[role]}"
            raise HTTPException(status.HTTP_403_FORBIDDEN, f"needs role {role} (you are {p.user.role}{lack})")
        return p

    dep.__name__ = f"require_{role}"
    return dep


def get_engine_principal(p: Annotated[Principal, Depends(get_principal)]) -> Principal:
    if p.kind != "engine":
        raise HTTPException(status.HTTP_403_FORBIDDEN, "the engine API needs an engine token")
    return p


CurrentUser = Annotated[Principal, Depends(require_role("viewer"))]
ViewerDep = CurrentUser
OperatorDep = Annotated[Principal, Depends(require_role("operator"))]
AdminDep = Annotated[Principal, Depends(require_role("admin"))]
EngineDep = Annotated[Principal, Depends(get_engine_principal)]
