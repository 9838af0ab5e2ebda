"""Records, designs, engines (user side) and the engine API bodies (contracts.md §3)."""

from __future__ import annotations

from datetime import datetime
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

from backend.schemas.common import Strict


class RecordPublic(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: int
    name: str
    source: str
    filename: str
    dt: float
    npts: int
    pga_g: float
    duration: float
    created_at: datetime


class RecordsPublic(BaseModel):
    data: list[RecordPublic]
    count: int


class DesignCreate(Strict):
    name: str = Field(min_length=1, max_length=200)
    auto: bool = False
    description: dict[str, Any]


class DesignEvaluate(Strict):
    auto: bool = False
    description: dict[str, Any]


class DesignPublic(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: int
    name: str
    auto: bool
    description: dict
    result: dict
    controller_tf: dict | None
    created_by: int | None
    created_at: datetime


class DesignsPublic(BaseModel):
    data: list[DesignPublic]
    count: int


class RigIn(BaseModel):
    """A rig an engine advertises (extra fields, e.g. an address, are kept out of the DB)."""

    name: str = Field(min_length=1, max_length=100)
    kind: str = Field(default="virtual", min_length=1, max_length=32)
    hardware: bool = False
    limits: dict[str, Any] = Field(default_factory=dict)


class RigPublic(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    name: str
    kind: str
    hardware: bool
    limits: dict


class EnginePublic(BaseModel):
    id: int
    name: str
    state: Literal["online", "offline"]
    registered_at: datetime
    last_seen: datetime
    rigs: list[RigPublic]
    run_id: int | None


class EnginesPublic(BaseModel):
    data: list[EnginePublic]
    count: int


# ---- engine API (contracts.md §3); bodies are lenient about extra fields from newer engines
class EngineRegister(BaseModel):
    name: str = Field(min_length=1, max_length=100)
    rigs: list[RigIn] = Field(min_length=1, max_length=50)

    @field_validator("rigs")
    @classmethod
    def _unique_names(cls, v: list[RigIn]) -> list[RigIn]:
        names = [r.name for r in v]
        if dups := sorted({n for n in names if names.count(n) > 1}):
            raise ValueError(f"rig names must be unique, repeated: {', '.join(dups)}")
        return v


class EngineRegistered(BaseModel):
    engine_id: int


MAX_INT = 2**31 - 1


class EngineClaim(BaseModel):
    engine_id: int = Field(ge=1, le=MAX_INT)
    # the engine keeps the same key until it gets an answer: a retried claim whose first answer
    # was lost returns the same run instead of orphaning it
    claim_key: str | None = Field(default=None, min_length=8, max_length=64, pattern=r"^[A-Za-z0-9_-]+$")


class EngineHeartbeat(BaseModel):
    engine_id: int = Field(ge=1, le=MAX_INT)
    run_id: int | None = Field(default=None, ge=1, le=MAX_INT)
    progress: float = Field(default=0.0, ge=0, le=1.0, allow_inf_nan=False)
    step: int = Field(default=0, ge=0, le=MAX_INT)


class AbortAnswer(BaseModel):
    abort: bool
    reason: str | None


class SamplesAnswer(AbortAnswer):
    stored_until: int


class EngineStart(BaseModel):
    snapshot: dict[str, Any]
    n_steps: int = Field(ge=0, le=MAX_INT)
    channels: list[str]


class EngineFinish(BaseModel):
    state: Literal["completed", "aborted", "failed"]
    reason: str | None = Field(default=None, max_length=500)
    trip_step: int | None = Field(default=None, ge=0, le=MAX_INT)
    n_samples: int = Field(ge=0, le=MAX_INT)
    indices: dict[str, Any] = Field(default_factory=dict)
    telemetry: dict[str, Any] = Field(default_factory=dict)


class ClaimRecord(BaseModel):
    name: str
    dt: float
    accel_g: list[float]


class ClaimAnswer(BaseModel):
    run_id: int
    spec: dict
    record: ClaimRecord


class RigLimitsUpdate(BaseModel):
    """Lab-set limits of a rig (keys of rt_engine.safety.Limits: stroke_m, force_n, voltage_min,
    voltage_max, velocity_mps, drift_m, timeout_steps)."""

    model_config = ConfigDict(extra="forbid")
    limits: dict[str, float]


class RigLimitsPublic(BaseModel):
    name: str
    lab_limits: dict
    updated_by: str | None = None
    updated_at: datetime | None = None


class RigInfo(BaseModel):
    name: str
    kind: str | None
    hardware: bool | None
    engine_ids: list[int]
    hard_limits: dict
    lab_limits: dict
    updated_by: str | None = None
    updated_at: datetime | None = None


class RigsPublic(BaseModel):
    data: list[RigInfo]
    count: int
