"""Webhook bodies and answers (docs/notices.md)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from backend.schemas.common import Strict, UtcTime

Event = Literal["finish", "trip", "estop"]
URL_PATTERN = r"^https?://[^\s/?#]+[^\s]*$"
EVENTS_DOC = ("finish: a run ended (any final state); trip: a run was stopped by a safety limit; "
              "estop: someone pressed e-stop (abort) on a running run")


class WebhookCreate(Strict):
    url: str = Field(..., max_length=2000, pattern=URL_PATTERN,
                     description="http(s) URL the JSON is POSTed to")
    name: str = Field("", max_length=100)
    events: list[Event] = Field(["finish", "trip", "estop"], min_length=1, max_length=3,
                                description=EVENTS_DOC)
    scope: Literal["own", "all"] = Field("own", description="own: runs you queued; all: every run")
    active: bool = True
    secret: str | None = Field(None, min_length=16, max_length=200,
                               description="the HMAC-SHA256 key; default: a random one, shown once")


class WebhookPatch(Strict):
    url: str | None = Field(None, max_length=2000, pattern=URL_PATTERN)
    name: str | None = Field(None, max_length=100)
    events: list[Event] | None = Field(None, min_length=1, max_length=3, description=EVENTS_DOC)
    scope: Literal["own", "all"] | None = None
    active: bool | None = None
    secret: str | None = Field(None, min_length=16, max_length=200, description="a new key")


class WebhookPublic(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    id: int
    user_id: int
    name: str
    url: str
    events: list[str]
    scope: str
    active: bool
    created_at: UtcTime
    last_attempt_at: UtcTime | None
    last_status: int | None
    last_error: str | None
    n_delivered: int
    n_failed: int


class WebhookCreated(WebhookPublic):
    secret: str = Field(..., description="the signature key: shown only here")


class WebhooksPublic(BaseModel):
    data: list[WebhookPublic]
    count: int
