"""Engines and their rigs, ground-motion records, QFT designs, the lab's per-rig limits and settings."""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import (
    JSON,
    Boolean,
    DateTime,
    Float,
    ForeignKey,
    Integer,
    LargeBinary,
    String,
    UniqueConstraint,
)
from sqlalchemy.orm import Mapped, mapped_column, relationship

from backend.core.db import utcnow
from backend.models.base import Base


class Engine(Base):
    __tablename__ = "engines"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(100), unique=True)
    token_id: Mapped[int | None] = mapped_column(ForeignKey("api_tokens.id", ondelete="SET NULL"),
                                                 nullable=True)
    registered_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)
    last_seen: Mapped[datetime] = mapped_column(DateTime, default=utcnow)
    rigs: Mapped[list[Rig]] = relationship(back_populates="engine", cascade="all, delete-orphan",
                                           lazy="selectin", order_by="Rig.id")


class Rig(Base):
    __tablename__ = "rigs"
    __table_args__ = (UniqueConstraint("engine_id", "name"),)
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    engine_id: Mapped[int] = mapped_column(ForeignKey("engines.id", ondelete="CASCADE"), index=True)
    name: Mapped[str] = mapped_column(String(100), index=True)
    kind: Mapped[str] = mapped_column(String(32), default="virtual")
    hardware: Mapped[bool] = mapped_column(Boolean, default=False)
    limits: Mapped[dict] = mapped_column(JSON, default=dict)
    engine: Mapped[Engine] = relationship(back_populates="rigs")


class Record(Base):
    """A ground motion (built-in or uploaded); ``accel_g`` is the unscaled record as float64 bytes."""

    __tablename__ = "records"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(100), unique=True)
    source: Mapped[str] = mapped_column(String(16))        # "builtin" | "upload"
    filename: Mapped[str] = mapped_column(String(300), default="")
    dt: Mapped[float] = mapped_column(Float)
    npts: Mapped[int] = mapped_column(Integer)
    pga_g: Mapped[float] = mapped_column(Float)
    accel_g: Mapped[bytes] = mapped_column(LargeBinary)
    uploaded_by: Mapped[int | None] = mapped_column(Integer, nullable=True)
    created_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)


class Design(Base):
    __tablename__ = "designs"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(200))
    auto: Mapped[bool] = mapped_column(Boolean, default=False)
    description: Mapped[dict] = mapped_column(JSON)
    result: Mapped[dict] = mapped_column(JSON)
    controller_tf: Mapped[dict | None] = mapped_column(JSON, nullable=True)
    created_by: Mapped[int | None] = mapped_column(Integer, nullable=True)
    created_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)


class RigLimit(Base):
    """Limits an admin sets for a rig name, applied to every run on that rig (tighter-of with the
    experiment's own overrides; the engine still bounds both by the rig's hard limits)."""

    __tablename__ = "rig_limits"
    rig_name: Mapped[str] = mapped_column(String(100), primary_key=True)
    limits: Mapped[dict] = mapped_column(JSON, default=dict)
    updated_by: Mapped[str] = mapped_column(String(100), default="")
    updated_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)


class RigSetting(Base):
    """Per-rig lab settings an admin sets. ``two_person``: a hardware run on the rig is claimed only
    once an operator other than its submitter approved it (``POST /runs/{id}/approve``)."""

    __tablename__ = "rig_settings"
    rig_name: Mapped[str] = mapped_column(String(100), primary_key=True)
    two_person: Mapped[bool] = mapped_column(Boolean, default=False)
    updated_by: Mapped[str] = mapped_column(String(100), default="")
    updated_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)
