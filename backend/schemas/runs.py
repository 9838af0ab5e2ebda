"""Runs: public views, filters, reorder."""

from __future__ import annotations

from datetime import datetime

from pydantic import BaseModel, ConfigDict, Field

from backend.schemas.common import Strict


class RunPublic(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: int
    experiment_id: int
    state: str
    priority: int
    record: str
    controller: str
    rig: str
    mode: str
    hardware: bool
    spec: dict
    n_steps: int
    step: int
    progress: float
    stored_until: int
    engine_id: int | None
    created_by: int | None
    created_at: datetime
    claimed_at: datetime | None
    started_at: datetime | None
    finished_at: datetime | None
    abort_requested: bool
    reason: str | None
    trip_step: int | None


class RunDetail(RunPublic):
    snapshot: dict | None
    telemetry: dict | None
    indices: dict | None = None


class RunsPublic(BaseModel):
    data: list[RunPublic]
    count: int


class RunReorder(Strict):
    priority: int = Field(ge=-1000, le=1000, description="higher runs first; ties by id")


class RunAbort(Strict):
    reason: str = Field(default="e-stop", max_length=300)


class IndicesPublic(BaseModel):
    run_id: int
    state: str
    indices: dict
