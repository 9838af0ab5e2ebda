"""A user's webhooks: JSON POSTed to a URL when a run ends, trips or is e-stopped (docs/notices.md)."""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import JSON, Boolean, DateTime, ForeignKey, Integer, String
from sqlalchemy.orm import Mapped, mapped_column

from backend.core.db import utcnow
from backend.models.base import Base

WEBHOOK_EVENTS = ("finish", "trip", "estop")


class Webhook(Base):
    __tablename__ = "webhooks"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    user_id: Mapped[int] = mapped_column(ForeignKey("users.id", ondelete="CASCADE"), index=True)
    name: Mapped[str] = mapped_column(String(100), default="")
    url: Mapped[str] = mapped_column(String(2000))
    secret: Mapped[str] = mapped_column(String(200))          # the HMAC-SHA256 key of the signature
    events: Mapped[list] = mapped_column(JSON)                # a subset of WEBHOOK_EVENTS
    scope: Mapped[str] = mapped_column(String(8), default="own")   # own: runs the user queued; all
    active: Mapped[bool] = mapped_column(Boolean, default=True)
    created_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)
    # the last delivery (after its retries): when, the receiver's HTTP status or the error
    last_attempt_at: Mapped[datetime | None] = mapped_column(DateTime, nullable=True)
    last_status: Mapped[int | None] = mapped_column(Integer, nullable=True)
    last_error: Mapped[str | None] = mapped_column(String(500), nullable=True)
    n_delivered: Mapped[int] = mapped_column(Integer, default=0)
    n_failed: Mapped[int] = mapped_column(Integer, default=0)
