"""Users and tokens."""

from __future__ import annotations

import secrets
from dataclasses import dataclass, field
from datetime import timedelta

from sqlalchemy import func, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from backend.core.db import utcnow
from backend.core.security import (
    ROLE_SCOPES,
    dummy_hash,
    hash_password,
    hash_token,
    new_token,
    verify_password,
)
from backend.crud.errors import Conflict, NotFound
from backend.models import ApiToken, Role, User


@dataclass
class Principal:
    """Who is calling: a user (with the scopes of the token and role) or an engine token."""

    kind: str                      # "user" | "engine"
    token: ApiToken
    user: User | None = None
    scopes: set[str] = field(default_factory=set)

    @property
    def actor(self) -> str:
        return f"user:{self.user.username}" if self.user else f"engine-token:{self.token.id}"

    @property
    def user_id(self) -> int | None:
        return self.user.id if self.user else None

    def has_role(self, role: str) -> bool:
        return self.user is not None and Role[self.user.role] >= Role[role]


def create_user(session: Session, username: str, password: str, role: str = "viewer", full_name: str = "",
                scrypt_n: int = 2**14) -> User:
    user = User(username=username, hashed_password=hash_password(password, n=scrypt_n), role=role,
                full_name=full_name)
    session.add(user)
    try:
        session.flush()
    except IntegrityError:
        session.rollback()
        raise Conflict(f"username {username!r} is taken") from None
    return user


def get_user(session: Session, user_id: int) -> User:
    user = session.get(User, user_id)
    if user is None:
        raise NotFound(f"user {user_id} not found")
    return user


def list_users(session: Session, skip: int, limit: int):
    rows = session.scalars(select(User).order_by(User.id).offset(skip).limit(limit)).all()
    return rows, session.scalar(select(func.count()).select_from(User))


def authenticate(session: Session, username: str, password: str, scrypt_n: int = 2**14) -> User | None:
    """The active user with this password, or None. An unknown or inactive user's password is
    checked against a dummy hash of cost ``scrypt_n``: the failure takes as long either way."""
    user, _ = authenticate_why(session, username, password, scrypt_n)
    return user


def authenticate_why(session: Session, username: str, password: str,
                     scrypt_n: int = 2**14) -> tuple[User | None, str]:
    """(the user, "") on success, else (None, why): "unknown user", "inactive user" or "wrong password"
    (for the audit log only; the caller's answer does not say which). Constant cost as above."""
    user = session.scalar(select(User).where(User.username == username))
    stored = user.hashed_password if user is not None and user.is_active else dummy_hash(scrypt_n)
    ok = verify_password(password, stored)
    if user is None:
        return None, "unknown user"
    if not user.is_active:
        return None, "inactive user"
    if not ok:
        return None, "wrong password"
    return user, ""


def set_password(session: Session, user: User, password: str, scrypt_n: int) -> int:
    """A new password for ``user``; their sign-in sessions (tokens named "login") are revoked, their
    automation tokens kept. Returns how many sessions were revoked."""
    user.hashed_password = hash_password(password, n=scrypt_n)
    rows = session.scalars(select(ApiToken).where(ApiToken.user_id == user.id, ApiToken.name == "login",
                                                  ApiToken.revoked.is_(False))).all()
    for r in rows:
        r.revoked = True
    return len(rows)


def list_tokens(session: Session, *, user_id: int | None = None, kind: str | None = None,
                include_revoked: bool = False, skip: int = 0, limit: int = 100):
    """API tokens, newest first (never their secrets: only the hash is stored)."""
    q = select(ApiToken)
    if user_id is not None:
        q = q.where(ApiToken.user_id == user_id)
    if kind is not None:
        q = q.where(ApiToken.kind == kind)
    if not include_revoked:
        q = q.where(ApiToken.revoked.is_(False))
    rows = session.scalars(q.order_by(ApiToken.id.desc()).offset(skip).limit(limit)).all()
    return rows, session.scalar(select(func.count()).select_from(q.subquery()))


def issue_token(session: Session, *, kind: str, user: User | None = None, name: str = "",
                scopes: list[str] | None = None, expires_minutes: int | None = None,
                engine_name: str | None = None) -> tuple[ApiToken, str]:
    """Create a token; returns (row, plaintext). Only the sha256 of the plaintext is stored.
    ``engine_name``: bind an engine token to that engine (see `backend.crud.engines.register`)."""
    if kind == "engine":
        scope_set = ["engine"]
    else:
        allowed = ROLE_SCOPES[user.role]
        scope_set = [s for s in allowed if scopes is None or s in scopes]
    plain = new_token("qfe" if kind == "engine" else "qft")
    row = ApiToken(token_hash=hash_token(plain), kind=kind, name=name, user_id=user.id if user else None,
                   scopes=" ".join(scope_set), engine_name=engine_name if kind == "engine" else None,
                   expires_at=utcnow() + timedelta(minutes=expires_minutes) if expires_minutes else None)
    session.add(row)
    session.flush()
    return row, plain


def resolve_token(session: Session, plain: str) -> Principal | None:
    """The principal of a bearer token, or None if unknown, revoked, expired or its user inactive."""
    row = session.scalar(select(ApiToken).where(ApiToken.token_hash == hash_token(plain)))
    if row is None or row.revoked or (row.expires_at is not None and row.expires_at <= utcnow()):
        return None
    if row.kind == "engine":
        return Principal("engine", row, None, {"engine"})
    user = session.get(User, row.user_id) if row.user_id else None
    if user is None or not user.is_active:
        return None
    # a token never grants more than the user's current role
    scopes = set(row.scopes.split()) & set(ROLE_SCOPES[user.role])
    return Principal("user", row, user, scopes)


def ensure_first_admin(session: Session, username: str, password: str | None,
                       scrypt_n: int = 2**14) -> str | None:
    """Create the first admin if there is no user; returns the password to print (once) or None."""
    if session.scalar(select(func.count()).select_from(User)):
        return None
    pw = password or secrets.token_urlsafe(12)
    create_user(session, username, pw, role="admin", full_name="first admin", scrypt_n=scrypt_n)
    session.commit()
    return pw
