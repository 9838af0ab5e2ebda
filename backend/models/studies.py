"""Studies (a sweep / Monte-Carlo of a base experiment) and their cases' results.

A case result is keyed by (study_id, case_index): storing it again is a no-op, so a resumed or
retried study never duplicates a case. The indices are columns (filter and sort in SQL on both
SQLite and Postgres); the varied parameters, the full resolved parameters and the envelope
violations are JSON.
"""

from __future__ import annotations

import enum
from datetime import datetime

from sqlalchemy import JSON, DateTime, Float, ForeignKey, Index, Integer, String
from sqlalchemy.orm import Mapped, mapped_column

from backend.core.db import utcnow
from backend.models.base import Base


class StudyState(enum.StrEnum):
    queued = "queued"
    running = "running"
    completed = "completed"
    failed = "failed"
    cancelled = "cancelled"


STUDY_FINAL_STATES = {StudyState.completed, StudyState.failed, StudyState.cancelled}
# API name of an index -> column of StudyCase
INDEX_COLUMNS = {"J1": "j1", "J2": "j2", "J3": "j3", "J4": "j4", "J5": "j5", "J6": "j6",
                 "tracking_delay_ms": "tracking_delay_ms", "tracking_rms_pct": "tracking_rms_pct",
                 "tracking_peak_pct": "tracking_peak_pct", "stroke_m": "stroke_m", "force_n": "force_n",
                 "velocity_mps": "velocity_mps", "voltage_max": "voltage_max", "drift_m": "drift_m",
                 "uncontrolled_peak_acc": "uncontrolled_peak_acc",
                 "uncontrolled_rms_acc": "uncontrolled_rms_acc"}


class Study(Base):
    __tablename__ = "studies"
    __table_args__ = (Index("ix_studies_queue", "state", "id"),)
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(200), default="")
    state: Mapped[str] = mapped_column(String(16), default=StudyState.queued.value)
    spec: Mapped[dict] = mapped_column(JSON)          # normalised (rt_engine.core.study.StudySpec.to_dict)
    request: Mapped[dict] = mapped_column(JSON)       # the body as posted
    n_cases: Mapped[int] = mapped_column(Integer)
    n_done: Mapped[int] = mapped_column(Integer, default=0)
    n_failed: Mapped[int] = mapped_column(Integer, default=0)
    n_tripped: Mapped[int] = mapped_column(Integer, default=0)
    cases_per_s: Mapped[float | None] = mapped_column(Float, nullable=True)   # the runner's measure
    runner: Mapped[str | None] = mapped_column(String(100), nullable=True)
    runner_token_id: Mapped[int | None] = mapped_column(Integer, nullable=True)
    claims: Mapped[int] = mapped_column(Integer, default=0)   # times claimed (1 + resumptions)
    created_by: Mapped[int | None] = mapped_column(Integer, nullable=True)
    created_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)
    started_at: Mapped[datetime | None] = mapped_column(DateTime, nullable=True)
    finished_at: Mapped[datetime | None] = mapped_column(DateTime, nullable=True)
    last_heartbeat: Mapped[datetime | None] = mapped_column(DateTime, nullable=True)
    reason: Mapped[str | None] = mapped_column(String(500), nullable=True)


class StudyCase(Base):
    __tablename__ = "study_cases"
    __table_args__ = (Index("ix_study_cases_group", "study_id", "group_index"),)
    study_id: Mapped[int] = mapped_column(ForeignKey("studies.id", ondelete="CASCADE"), primary_key=True)
    case_index: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=False)
    group_index: Mapped[int] = mapped_column(Integer)
    sample_index: Mapped[int] = mapped_column(Integer)
    status: Mapped[str] = mapped_column(String(16))              # ok | tripped | failed
    reason: Mapped[str | None] = mapped_column(String(500), nullable=True)
    j1: Mapped[float | None] = mapped_column(Float, nullable=True)
    j2: Mapped[float | None] = mapped_column(Float, nullable=True)
    j3: Mapped[float | None] = mapped_column(Float, nullable=True)
    j4: Mapped[float | None] = mapped_column(Float, nullable=True)
    j5: Mapped[float | None] = mapped_column(Float, nullable=True)
    j6: Mapped[float | None] = mapped_column(Float, nullable=True)
    tracking_delay_ms: Mapped[float | None] = mapped_column(Float, nullable=True)
    tracking_rms_pct: Mapped[float | None] = mapped_column(Float, nullable=True)
    tracking_peak_pct: Mapped[float | None] = mapped_column(Float, nullable=True)
    stroke_m: Mapped[float | None] = mapped_column(Float, nullable=True)
    force_n: Mapped[float | None] = mapped_column(Float, nullable=True)
    velocity_mps: Mapped[float | None] = mapped_column(Float, nullable=True)
    voltage_max: Mapped[float | None] = mapped_column(Float, nullable=True)
    drift_m: Mapped[float | None] = mapped_column(Float, nullable=True)
    uncontrolled_peak_acc: Mapped[float | None] = mapped_column(Float, nullable=True)
    uncontrolled_rms_acc: Mapped[float | None] = mapped_column(Float, nullable=True)
    varied: Mapped[dict] = mapped_column(JSON)
    params: Mapped[dict | None] = mapped_column(JSON, nullable=True)
    violations: Mapped[list | None] = mapped_column(JSON, nullable=True)
    created_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)


class StudyCaseRun(Base):
    """A run made from a study's case: ``signals`` (its full signals re-simulated and stored as a
    completed run, POST /studies/{id}/signals) or ``queued`` (the case queued as an ordinary
    paced/hardware experiment, POST /studies/{id}/cases/{index}/run)."""

    __tablename__ = "study_case_runs"
    __table_args__ = (Index("ix_study_case_runs_case", "study_id", "case_index"),)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"), primary_key=True)
    study_id: Mapped[int] = mapped_column(ForeignKey("studies.id", ondelete="CASCADE"))
    case_index: Mapped[int] = mapped_column(Integer)
    kind: Mapped[str] = mapped_column(String(16))          # signals | queued
    created_at: Mapped[datetime] = mapped_column(DateTime, default=utcnow)
