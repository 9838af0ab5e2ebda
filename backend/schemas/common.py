"""Shared schema bits."""

from __future__ import annotations

import re
from datetime import datetime
from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, WithJsonSchema, field_validator

# Times are stored and answered as naive UTC, ISO 8601 without an offset (docs/backend.md); the
# schema says so (an RFC 3339 "date-time" would require the offset).
UtcTime = Annotated[datetime, WithJsonSchema({
    "type": "string", "pattern": r"^\d{4}-\d{2}-\d{2}T\d{2}:\d{2}:\d{2}(\.\d+)?$",
    "description": "UTC, ISO 8601 without offset, e.g. 2026-12-13T21:04:50.123456"})]


class Strict(BaseModel):
    """Request bodies: unknown fields are refused (a typo is a 422, not silently ignored)."""

    model_config = ConfigDict(extra="forbid")


class Message(BaseModel):
    detail: str


# tags: short words, lower-cased on the way in; no quotes, spaces or commas (a tag filter is a
# comma list, and the stored JSON list is searched for the quoted tag)
TAG_PATTERN = r"^[a-z0-9][a-z0-9_.:+-]{0,31}$"
MAX_TAGS = 20
MAX_NOTES = 10000


class NotesTagsPatch(Strict):
    """PATCH body of a run or an experiment: either field may be left out (then it is kept)."""

    notes: str | None = Field(default=None, max_length=MAX_NOTES)
    tags: list[str] | None = Field(default=None, max_length=MAX_TAGS,
                                   description=f"at most {MAX_TAGS} tags, each 1-32 of a-z 0-9 _ . : + - "
                                   "(lower-cased; duplicates dropped)")

    @field_validator("tags", mode="before")
    @classmethod
    def _normalise_tags(cls, v):
        if not isinstance(v, list):
            return v
        return [t.strip().lower() if isinstance(t, str) else t for t in v]

    @field_validator("tags")
    @classmethod
    def _check_tags(cls, v: list[str] | None) -> list[str] | None:
        if v is None:
            return v
        bad = [t for t in v if not re.match(TAG_PATTERN, t)]
        if bad:
            raise ValueError(f"bad tag(s) {bad}: each 1-32 characters of a-z 0-9 _ . : + -, "
                             "starting with a letter or digit")
        return list(dict.fromkeys(v))


class ErrorBody(BaseModel):
    """Every error answer but 422: 401 (no or bad token), 403 (role, scope, another engine's run),
    404, 409 (state conflict), 429 (too many failed logins), 503."""

    detail: str


class ValidationErrorItem(BaseModel):
    loc: list[str | int]
    msg: str
    type: str


class ValidationErrorBody(BaseModel):
    """The 422 answer: ``detail`` in one readable line, ``errors`` one per bad field (``loc``
    names it, e.g. ``["body", "dt"]``)."""

    detail: str
    errors: list[ValidationErrorItem]
