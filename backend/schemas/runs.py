"""Runs: public views, filters, reorder."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from backend.schemas.common import Strict, UtcTime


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
    created_at: UtcTime
    claimed_at: UtcTime | None
    started_at: UtcTime | None
    finished_at: UtcTime | None
    abort_requested: bool
    reason: str | None
    fail_cause: str | None = Field(None, description="why a failed run failed: engine_lost (the heartbeat "
                                   "watchdog), engine_refused, loop_died, engine_error; null otherwise")
    trip_step: int | None
    experiment_name: str = ""
    notes: str = ""
    tags: list[str] = Field(default_factory=list)
    approved_by: int | None = None
    approved_at: UtcTime | None = None


class RunDetail(RunPublic):
    snapshot: dict | None
    telemetry: dict | None
    indices: dict | None = None
    provenance: dict | None = Field(default=None, description="what reproduces the run, from its snapshot: "
                                    "software versions, git commit, spec/record/snapshot sha256")


class RunRerun(Strict):
    name: str | None = Field(default=None, max_length=200, description='default "rerun of #id (name)"')
    priority: int = Field(default=0, ge=-1000, le=1000)


class RerunPublic(BaseModel):
    source_run_id: int
    experiment_id: int
    run_id: int
    name: str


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
