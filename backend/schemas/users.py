"""Login, users, tokens, audit entries."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from backend.schemas.common import Strict, UtcTime

RoleName = Literal["viewer", "operator", "admin"]
Username = Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.@-]+$")


class TokenPublic(BaseModel):
    access_token: str
    token_type: str = "bearer"
    expires_at: UtcTime | None
    scopes: list[str]


class UserCreate(Strict):
    username: str = Username
    password: str = Field(min_length=8, max_length=200)
    role: RoleName = "viewer"
    full_name: str = Field(default="", max_length=200)


class UserUpdate(Strict):
    password: str | None = Field(default=None, min_length=8, max_length=200)
    role: RoleName | None = None
    full_name: str | None = Field(default=None, max_length=200)
    is_active: bool | None = None


class PasswordReset(Strict):
    password: str = Field(min_length=8, max_length=200, description="the user's new password")


class PasswordResetDone(BaseModel):
    user_id: int
    sessions_revoked: int = Field(description="the user's sign-in tokens revoked (automation tokens kept)")


class UserPublic(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: int
    username: str
    full_name: str
    role: RoleName
    is_active: bool
    created_at: UtcTime


class UsersPublic(BaseModel):
    data: list[UserPublic]
    count: int


class ApiTokenCreate(Strict):
    name: str = Field(default="", max_length=200)
    scopes: list[Literal["read", "operate", "admin"]] | None = None   # default: all the role allows
    expires_minutes: int | None = Field(default=None, gt=0, le=60 * 24 * 366)


class EngineTokenCreate(Strict):
    name: str = Field(default="engine", max_length=200)
    engine_name: str | None = Field(default=None, min_length=1, max_length=100,
                                    description="bind the token to this engine name (it may register only "
                                                "under it; an engine of that name registered with another "
                                                "token is handed over and the old token revoked). Default: "
                                                "bound to the name it first registers")
    expires_minutes: int | None = Field(default=None, gt=0, le=60 * 24 * 366 * 10)


class ApiTokenPublic(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: int
    kind: str
    name: str
    user_id: int | None
    scopes: str
    expires_at: UtcTime | None
    revoked: bool
    created_at: UtcTime
    engine_name: str | None = None


class ApiTokensPublic(BaseModel):
    data: list[ApiTokenPublic]
    count: int


class ApiTokenCreated(ApiTokenPublic):
    token: str   # shown once


class AuditPublic(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: int
    at: UtcTime
    actor: str
    user_id: int | None
    action: str
    target: str
    detail: dict


class AuditsPublic(BaseModel):
    data: list[AuditPublic]
    count: int
