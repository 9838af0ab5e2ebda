"""Experiments (a spec or a batch), runs, their signal chunks and indices."""

from __future__ import annotations

import enum
from datetime import datetime

from sqlalchemy import (
    JSON,
    Boolean,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    LargeBinary,
    String,
    Text,
    select,
    text,
)
from sqlalchemy.orm import Mapped, column_property, mapped_column

from backend.core.db import utcnow
from backend.models.base import Base


class RunState(enum.StrEnum):
    queued = "queued"
    running = "running"
    completed = "completed"
    failed = "failed"
    aborted = "aborted"
    cancelled = "cancelled"


FINAL_STATES = {RunState.completed, RunState.failed, RunState.aborted, RunState.cancelled}


class FailCause(enum.StrEnum):
    """Why a run is ``failed`` (``runs.fail_cause``; null for a run in any other state)."""

    engine_lost = "engine_lost"          # the heartbeat watchdog: its engine died or went silent
    engine_refused = "engine_refused"    # the engine refused the spec at preparation
    loop_died = "loop_died"              # the engine's real-time loop process died mid-run
    engine_error = "engine_error"        # any other failure the engine reported


class Experiment(Base):
    __tablename__ = "experiments"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(200), default="")
    request: Mapped[dict] = mapped_column(JSON)     # the body as posted
    created_by: Mapped[int | None] = mapped_column(Integer, nullable=True)
    created_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)
    notes: Mapped[str] = mapped_column(Text, default="", server_default="")
    tags: Mapped[list] = mapped_column(JSON, default=list, server_default=text("'[]'"))


class Run(Base):
    __tablename__ = "runs"
    __table_args__ = (Index("ix_runs_queue", "state", "priority", "id"),)
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    experiment_id: Mapped[int] = mapped_column(ForeignKey("experiments.id", ondelete="CASCADE"), index=True)
    state: Mapped[str] = mapped_column(String(16), default=RunState.queued.value, index=True)
    priority: Mapped[int] = mapped_column(Integer, default=0)
    record: Mapped[str] = mapped_column(String(100), index=True)
    controller: Mapped[str] = mapped_column(String(32), index=True)
    rig: Mapped[str] = mapped_column(String(100))
    mode: Mapped[str] = mapped_column(String(16))
    hardware: Mapped[bool] = mapped_column(Boolean, default=False)
    spec: Mapped[dict] = mapped_column(JSON)
    snapshot: Mapped[dict | None] = mapped_column(JSON, nullable=True)
    n_steps: Mapped[int] = mapped_column(Integer, default=0)
    step: Mapped[int] = mapped_column(Integer, default=0)
    progress: Mapped[float] = mapped_column(Float, default=0.0)
    stored_until: Mapped[int] = mapped_column(Integer, default=0)   # contiguous samples from row 0
    n_stored: Mapped[int] = mapped_column(Integer, default=0)       # all rows stored (gaps included)
    engine_id: Mapped[int | None] = mapped_column(ForeignKey("engines.id", ondelete="SET NULL"),
                                                  nullable=True)
    created_by: Mapped[int | None] = mapped_column(Integer, nullable=True)
    created_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)
    claimed_at: Mapped[datetime | None] = mapped_column(DateTime, nullable=True)
    # the engine's idempotency key of the claim request (a retried claim gets the same run back)
    claim_key: Mapped[str | None] = mapped_column(String(64), nullable=True)
    started_at: Mapped[datetime | None] = mapped_column(DateTime, nullable=True)
    finished_at: Mapped[datetime | None] = mapped_column(DateTime, nullable=True)
    last_heartbeat: Mapped[datetime | None] = mapped_column(DateTime, nullable=True)
    abort_requested: Mapped[bool] = mapped_column(Boolean, default=False)
    reason: Mapped[str | None] = mapped_column(String(500), nullable=True)   # for people
    fail_cause: Mapped[str | None] = mapped_column(String(32), nullable=True)  # a FailCause, for code
    trip_step: Mapped[int | None] = mapped_column(Integer, nullable=True)
    telemetry: Mapped[dict | None] = mapped_column(JSON, nullable=True)
    notes: Mapped[str] = mapped_column(Text, default="", server_default="")
    tags: Mapped[list] = mapped_column(JSON, default=list, server_default=text("'[]'"))
    # read with the run in the same SELECT (no query per listed run)
    experiment_name: Mapped[str] = column_property(
        select(Experiment.name).where(Experiment.id == experiment_id).correlate_except(Experiment)
        .scalar_subquery())
    # the two-person rule: the operator (not the submitter) who approved the run, and when
    approved_by: Mapped[int | None] = mapped_column(Integer, nullable=True)
    approved_at: Mapped[datetime | None] = mapped_column(DateTime, nullable=True)


class RunSignalChunk(Base):
    """``n`` sample rows from row ``start``: little-endian float64, row-major n x N_CHANNELS."""

    __tablename__ = "run_signal_chunks"
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"), primary_key=True)
    start: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=False)
    n: Mapped[int] = mapped_column(Integer)
    data: Mapped[bytes] = mapped_column(LargeBinary)


class RunIndices(Base):
    __tablename__ = "run_indices"
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"), primary_key=True)
    indices: Mapped[dict] = mapped_column(JSON)
    created_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)
