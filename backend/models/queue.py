"""The lab queue's state: one row, so it survives a backend restart and every backend process
sharing the database sees the same state."""

from __future__ import annotations

import enum
from datetime import datetime

from sqlalchemy import DateTime, Integer, String
from sqlalchemy.orm import Mapped, mapped_column

from backend.core.db import utcnow
from backend.models.base import Base

__all__ = ["LabQueue", "QueueState", "QUEUE_ROW_ID"]

QUEUE_ROW_ID = 1


class QueueState(enum.StrEnum):
    armed = "armed"     # engines claim queued runs
    paused = "paused"   # the current run finishes, nothing new starts
    held = "held"       # after an e-stop: running runs aborted, nothing starts until re-armed


class LabQueue(Base):
    """The singleton row (id 1, made by migration 0005) holding the queue's state and who set it."""

    __tablename__ = "lab_queue"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    state: Mapped[str] = mapped_column(String(16), default=QueueState.armed.value)
    since: Mapped[datetime] = mapped_column(DateTime, default=utcnow)
    by: Mapped[str] = mapped_column(String(100), default="")
    reason: Mapped[str] = mapped_column(String(300), default="")
