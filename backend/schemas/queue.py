"""The lab queue: its state, and the bodies of e-stop / pause / arm."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

from backend.schemas.common import Strict, UtcTime

__all__ = ["QueuePublic", "QueueEstop", "QueueEstopAnswer", "QueuePause", "QueueArm"]


class QueuePublic(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    state: Literal["armed", "paused", "held"]
    since: UtcTime
    by: str
    reason: str


class QueueEstopAnswer(QueuePublic):
    aborted_runs: list[int] = Field(description="the running runs this e-stop aborted")


class QueueEstop(Strict):
    reason: str = Field(default="e-stop", max_length=300)


class QueuePause(Strict):
    reason: str = Field(default="paused", max_length=300)


class QueueArm(Strict):
    """Re-arming starts runs again: who did it and why is recorded (required, not blank)."""

    reason: str = Field(max_length=300)

    @field_validator("reason")
    @classmethod
    def _not_blank(cls, v: str) -> str:
        if not v.strip():
            raise ValueError("must not be empty: say why the queue may run again")
        return v.strip()
