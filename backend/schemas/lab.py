"""Records, designs, engines (user side) and the engine API bodies (contracts.md §3)."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator
from pydantic_core import PydanticCustomError

from backend.schemas.common import Strict, UtcTime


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
    created_at: UtcTime


class RecordsPublic(BaseModel):
    data: list[RecordPublic]
    count: int


# Upper bounds on a design's search options for a web request (the toolbox allows more: maxiter
# 10000, popsize 200, 600 s), so that one request cannot hold a server thread, and the toolbox
# (one evaluation at a time, backend.crud.designs), for minutes. "auto" is the loop shaper,
# "auto_prefilter" the prefilter search (docs/qft.md); smaller values and the rest of the
# description are the toolbox's to check.
SEARCH_CAPS: dict[str, dict[str, float]] = {
    "auto": {"maxiter": 1000, "popsize": 50, "time_limit_s": 30.0},
    "auto_prefilter": {"maxiter": 1000, "time_limit_s": 30.0},
}


def _cap_searches(description: dict[str, Any]) -> dict[str, Any]:
    errors = []
    for key, caps in SEARCH_CAPS.items():
        opts = description.get(key)
        if not isinstance(opts, dict):
            continue
        for opt, cap in caps.items():
            x = opts.get(opt)
            if isinstance(x, int | float) and not isinstance(x, bool) and x > cap:
                errors.append({"type": PydanticCustomError(
                    "search_cap", "at most {cap} for a request to the server (so one design cannot hold "
                    "it for minutes)", {"cap": cap}), "loc": (key, opt), "input": x})
    if errors:   # raised here, pydantic reports them under description.<key>.<opt>
        raise ValidationError.from_exception_data("description", errors)
    return description


class DesignCreate(Strict):
    name: str = Field(min_length=1, max_length=200)
    auto: bool = False
    description: dict[str, Any]

    _caps = field_validator("description")(_cap_searches)


class DesignEvaluate(Strict):
    auto: bool = False
    description: dict[str, Any]
    parts: Literal["all", "analysis"] = "all"

    _caps = field_validator("description")(_cap_searches)


class DesignExport(Strict):
    controller: dict[str, Any]
    format: Literal["python", "matlab", "json"] = "python"
    name: str = Field(default="design", min_length=1, max_length=200)


class DesignPublic(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: int
    name: str
    auto: bool
    description: dict
    result: dict
    controller_tf: dict | None
    created_by: int | None
    created_at: UtcTime


class DesignsPublic(BaseModel):
    data: list[DesignPublic]
    count: int


class RigIn(BaseModel):
    """A rig an engine advertises (extra fields, e.g. an address, are kept out of the DB)."""

    name: str = Field(min_length=1, max_length=100)
    kind: str = Field(default="virtual", min_length=1, max_length=32)
    hardware: bool = False
    limits: dict[str, Any] = Field(default_factory=dict, max_length=50,
                                   description="hard limits (rt_engine.core.safety.Limits keys, checked as "
                                               "the engine's Limits checks them); unknown keys are kept "
                                               "and ignored")

    @field_validator("limits")
    @classmethod
    def _limits_are_limits(cls, v: dict[str, Any]) -> dict[str, Any]:
        from dataclasses import fields

        from rt_engine.core.safety import Limits, LimitsError

        known = {f.name for f in fields(Limits)}
        try:
            Limits.from_dict({k: x for k, x in v.items() if k in known})
        except (LimitsError, OverflowError) as exc:   # NaN, "abc", <= 0, voltage_min >= voltage_max
            raise ValueError(str(exc)) from None
        return v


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
    registered_at: UtcTime
    last_seen: UtcTime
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
    fail_cause: Literal["engine_refused", "loop_died", "engine_error"] | None = Field(
        default=None, description="why a failed run failed (default engine_error); only with state failed")
    trip_step: int | None = Field(default=None, ge=0, le=MAX_INT)
    n_samples: int = Field(ge=0, le=MAX_INT)
    indices: dict[str, Any] = Field(default_factory=dict)
    telemetry: dict[str, Any] = Field(default_factory=dict)

    @field_validator("fail_cause")
    @classmethod
    def _only_when_failed(cls, v, info):
        if v is not None and info.data.get("state") != "failed":
            raise ValueError(f"only a failed run has a fail_cause (state is {info.data.get('state')!r})")
        return v


class ClaimRecord(BaseModel):
    name: str
    dt: float
    accel_g: list[float]


class ClaimAnswer(BaseModel):
    run_id: int
    spec: dict
    record: ClaimRecord


class RigLimitsUpdate(BaseModel):
    """Lab-set limits of a rig (keys of rt_engine.core.safety.Limits: stroke_m, force_n, voltage_min,
    voltage_max, velocity_mps, drift_m, timeout_steps)."""

    model_config = ConfigDict(extra="forbid")
    limits: dict[str, float]


class RigLimitsPublic(BaseModel):
    name: str
    lab_limits: dict
    updated_by: str | None = None
    updated_at: UtcTime | None = None


class RigSettingsUpdate(BaseModel):
    """Per-rig lab settings. ``two_person``: hardware runs on the rig need a second operator's
    approval (``POST /runs/{id}/approve``) before an engine may claim them."""

    model_config = ConfigDict(extra="forbid")
    two_person: bool


class RigSettingsPublic(BaseModel):
    name: str
    two_person: bool
    updated_by: str | None = None
    updated_at: UtcTime | None = None


class RigInfo(BaseModel):
    name: str
    kind: str | None
    hardware: bool | None
    engine_ids: list[int]
    hard_limits: dict = Field(description="the tightest over the engines advertising the rig")
    lab_limits: dict
    effective_limits: dict = Field(description="hard_limits tightened by lab_limits: the ceilings a run's "
                                   "own limit overrides must stay under")
    updated_by: str | None = None
    updated_at: UtcTime | None = None
    two_person: bool = False


class RigsPublic(BaseModel):
    data: list[RigInfo]
    count: int
