"""Typed dependencies: the DB session, who is calling, role checks, the engine principal."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Annotated, TypeVar

import anyio.to_thread
from fastapi import Depends, HTTPException, Path, Request, status
from fastapi.security import OAuth2PasswordBearer
from sqlalchemy.orm import Session
from starlette.requests import HTTPConnection

from backend.core.config import Settings
from backend.core.db import utcnow
from backend.crud.users import Principal, resolve_token
from backend.engine_commands import CommandHub
from backend.live import LiveHub
from backend.models import Role

T = TypeVar("T")
MAX_ID = 2**31 - 1   # ids are 32-bit INTEGER columns
IdPath = Annotated[int, Path(ge=1, le=MAX_ID)]
oauth2 = OAuth2PasswordBearer(tokenUrl="/api/v1/auth/token", auto_error=False)
ROLE_SCOPE = {"viewer": "read", "operator": "operate", "admin": "admin"}


def get_db(request: HTTPConnection) -> Iterator[Session]:   # HTTP routes and WebSockets alike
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


async def get_commands(request: Request) -> CommandHub:   # async: no thread-pool hop
    return request.app.state.commands


SessionDep = Annotated[Session, Depends(get_db)]
SettingsDep = Annotated[Settings, Depends(get_settings)]
HubDep = Annotated[LiveHub, Depends(get_hub)]
CommandsDep = Annotated[CommandHub, Depends(get_commands)]
TokenDep = Annotated[str | None, Depends(oauth2)]


def _unauthorized(msg: str) -> HTTPException:
    return HTTPException(status.HTTP_401_UNAUTHORIZED, msg, headers={"WWW-Authenticate": "Bearer"})


def principal_of(session: Session, token: str | None) -> Principal:
    """The caller of a bearer token (401 if missing, invalid, expired or revoked)."""
    if not token:
        raise _unauthorized("not authenticated: send 'Authorization: Bearer <token>'")
    p = resolve_token(session, token)
    if p is None:
        raise _unauthorized("invalid, expired or revoked token")
    return p


def get_principal(conn: HTTPConnection, session: SessionDep, token: TokenDep) -> Principal:
    p = principal_of(session, token)
    remember_operator(conn, token, p)
    return p


def remember_operator(conn: HTTPConnection, token: str, p: Principal) -> None:
    """A token just verified that may e-stop: kept for the e-stop's push before any read
    (backend/estop_fast.py)."""
    if p.kind == "user" and p.has_role("operator") and ROLE_SCOPE["operator"] in p.scopes:
        exp = p.token.expires_at
        left = None if exp is None else (exp - utcnow()).total_seconds()
        conn.app.state.operator_tokens.remember(token, p.actor, p.user_id, left)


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


def engine_principal_of(session: Session, token: str | None) -> Principal:
    """The engine of a bearer token (401 as `principal_of`; 403 for a user token)."""
    p = principal_of(session, token)
    if p.kind != "engine":
        raise HTTPException(status.HTTP_403_FORBIDDEN, "the engine API needs an engine token")
    return p


async def in_run_path(request: Request, work: Callable[[Session], T]) -> T:
    """``work(session)`` on the run path: a thread of the run path's own limiter and a session of
    its own pool (``app.state.run_sessionmaker``), so no user request -- however many, however
    slow -- keeps an engine's call or the watchdog waiting."""
    app = request.app

    def call() -> T:
        with app.state.run_sessionmaker() as session:
            try:
                return work(session)
            except Exception:
                session.rollback()
                raise

    return await anyio.to_thread.run_sync(call, limiter=app.state.run_limiter)


async def get_run_path_engine(request: Request, token: TokenDep) -> Principal:
    """The engine principal, resolved on the run path (before the body is validated: 401/403 first)."""
    return await in_run_path(request, lambda session: engine_principal_of(session, token))


CurrentUser = Annotated[Principal, Depends(require_role("viewer"))]
ViewerDep = CurrentUser
OperatorDep = Annotated[Principal, Depends(require_role("operator"))]
AdminDep = Annotated[Principal, Depends(require_role("admin"))]
EngineDep = Annotated[Principal, Depends(get_run_path_engine)]   # the engine API's caller


def get_engine_principal(p: Annotated[Principal, Depends(get_principal)]) -> Principal:
    """The engine principal on the request's own session: for the engine's command WebSocket
    (no run-path hop there; it is opened once per engine connection)."""
    if p.kind != "engine":
        raise HTTPException(status.HTTP_403_FORBIDDEN, "the engine API needs an engine token")
    return p


EngineWsDep = Annotated[Principal, Depends(get_engine_principal)]
