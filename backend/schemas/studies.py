"""Studies: the posted study, its public views, and the study-runner API bodies."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, Field, field_validator

from backend.schemas.common import Strict, UtcTime
from backend.schemas.experiments import ExperimentCreate
from backend.schemas.lab import ClaimRecord

FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]

StudyStateName = Literal["queued", "running", "completed", "failed", "cancelled"]
CaseStatus = Literal["ok", "tripped", "failed"]


class GridAxisIn(Strict):
    param: str = Field(min_length=1, max_length=100, description="record, scale, controller, design_id, "
                       "controller_tf, dt, duration, law.*, realism.*, damper.*, actuator.*, structure.*")
    values: list[Any] = Field(min_length=1, max_length=1000)


class RandomParamIn(Strict):
    param: str = Field(min_length=1, max_length=100, description="damper.*, actuator.*, structure.*")
    dist: Literal["uniform", "normal"]
    pct: float = Field(gt=0, le=100, allow_inf_nan=False,
                       description="uniform: +-pct % of the nominal value; normal: sigma = pct %")


class TemplateIn(Strict):
    """The template of a saved QFT design: its plant's uncertain parameters, sampled at the
    vertices of their box and at ``samples`` interior points (docs/studies.md)."""

    design_id: int = Field(ge=1, le=2**31 - 1, description="a saved QFT design (GET /designs)")
    map: dict[str, str | None] | None = Field(
        default=None, max_length=50, description="design parameter -> simulation parameter (damper.*, "
        "structure.*, actuator.*) or null (left to the model); over the default map of the paper's names")


class RandomIn(Strict):
    samples: int = Field(default=0, ge=0, le=20_000,
                         description="random plants (with a template: its interior points, beside its "
                                     "vertices)")
    seed: int = Field(default=0, ge=0, le=2**63 - 1)
    nominal: bool = Field(default=False, description="sample 0 is the unperturbed plant")
    params: list[RandomParamIn] = Field(default_factory=list, max_length=100)
    template: TemplateIn | None = None


class StudyCreate(Strict):
    """A study: the base experiment (virtual rig, fast mode) and its axes (docs/studies.md)."""

    name: str = Field(default="", max_length=200)
    base: ExperimentCreate = Field(default_factory=ExperimentCreate,
                                   description="the experiment every case starts from (its run spec is "
                                               "checked by the core as POST /experiments checks it)")
    grid: list[GridAxisIn] = Field(default_factory=list, max_length=20)
    random: RandomIn | None = None
    thresholds: dict[str, FiniteFloat] = Field(
        default_factory=dict, max_length=20, description="index -> x: the summary counts cases below x")
    envelope_rig: str | None = Field(default=None, min_length=1, max_length=100,
                                     description="judge 'tripped' against this rig's effective limits "
                                                 "(default: the virtual rig's)")

    @field_validator("base")
    @classmethod
    def _no_batch(cls, v: ExperimentCreate) -> ExperimentCreate:
        if v.batch is not None:
            raise ValueError("a study's base has no batch: give records and controllers as grid axes")
        return v


class StudyPublic(BaseModel):
    id: int
    name: str
    state: StudyStateName
    n_cases: int
    n_done: int
    n_failed: int
    n_tripped: int
    progress: float = Field(description="n_done / n_cases")
    cases_per_s: float | None = Field(description="throughput the runner measured (this claim)")
    eta_s: float | None = Field(description="remaining cases / cases_per_s while running")
    runner: str | None
    claims: int = Field(description="times a runner claimed it (more than 1: it was resumed)")
    created_at: UtcTime
    started_at: UtcTime | None
    finished_at: UtcTime | None
    last_heartbeat: UtcTime | None
    reason: str | None
    spec: dict


class StudiesPublic(BaseModel):
    data: list[StudyPublic]
    count: int


class StudyCasePublic(BaseModel):
    index: int
    group: int
    sample: int
    status: CaseStatus
    reason: str | None
    varied: dict
    indices: dict[str, float | None]
    violations: list[str]


class CaseRunLink(BaseModel):
    run_id: int
    kind: Literal["signals", "queued"]


class StudyCaseDetail(StudyCasePublic):
    params: dict | None
    runs: list[CaseRunLink] = Field(default_factory=list, description="runs made from this case")


IndexName = Literal["J1", "J2", "J3", "J4", "J5", "J6", "tracking_delay_ms", "tracking_rms_pct",
                    "tracking_peak_pct", "stroke_m", "force_n", "velocity_mps", "voltage_max", "drift_m"]


class StudySignalsIn(Strict):
    """Which cases to re-run with full signals: ``cases`` by index, or the ``worst`` N by ``by``."""

    cases: list[int] | None = Field(default=None, min_length=1, max_length=10)
    worst: int = Field(default=5, ge=1, le=10)
    by: IndexName = "J1"
    order: Literal["asc", "desc"] = Field(default="desc",
                                          description="desc: the largest values are the worst")

    @field_validator("cases")
    @classmethod
    def _indices(cls, v):
        if v is not None and (any(i < 0 for i in v) or len(set(v)) != len(v)):
            raise ValueError("case indices must be distinct and >= 0")
        return v


class SignalRun(BaseModel):
    index: int
    run_id: int
    created: bool = Field(description="false: the case's signals run already existed")
    max_rel_diff: float | None = Field(description="largest relative difference between the re-simulated "
                                                   "and the stored indices")


class StudySignalsAnswer(BaseModel):
    runs: list[SignalRun]


class CaseRunIn(Strict):
    """Queue a case as an ordinary experiment (paced on the virtual rig by default)."""

    rig: str = Field(default="virtual", min_length=1, max_length=100)
    mode: Literal["realtime", "fast"] = "realtime"
    priority: int = Field(default=0, ge=-1000, le=1000)
    nominal_plant: bool = Field(default=False, description="accept running a case with a perturbed plant "
                                "on the nominal plant (a run spec has no plant parameters)")


class CaseRunAnswer(BaseModel):
    experiment_id: int
    run_ids: list[int]
    dropped: list[str] = Field(description="case parameters the run does not carry (nominal instead)")


class StudyCasesPublic(BaseModel):
    data: list[StudyCasePublic]
    count: int = Field(description="cases matching the filters")


# --- the study-runner API (engine tokens) ----------------------------------------------------
class StudyClaim(Strict):
    runner: str = Field(min_length=1, max_length=100)


class StudyClaimAnswer(BaseModel):
    study_id: int
    spec: dict
    records: dict[str, ClaimRecord]
    done: list[int] = Field(description="case indices already stored: run only the others")


class CaseResultIn(Strict):
    index: int = Field(ge=0, le=10**9)
    group: int = Field(ge=0, le=10**9)
    sample: int = Field(ge=0, le=10**9)
    status: CaseStatus
    reason: str | None = Field(default=None, max_length=2000)
    indices: dict[str, float | None] = Field(default_factory=dict, max_length=40)
    violations: list[str] = Field(default_factory=list, max_length=20)
    varied: dict = Field(default_factory=dict)
    params: dict | None = None
    record: str | None = Field(default=None, max_length=500)
    duration: float | None = None


class StudyResults(Strict):
    runner: str = Field(min_length=1, max_length=100)
    results: list[CaseResultIn] = Field(max_length=2000)
    cases_per_s: float | None = Field(default=None, ge=0, allow_inf_nan=False)


class StudyResultsAnswer(BaseModel):
    stored: int = Field(description="results new to the database (a repeat is ignored)")
    n_done: int
    stop: bool = Field(description="stop this study (cancelled, or taken over by another runner)")
    reason: str | None = None


class StudyHeartbeat(Strict):
    runner: str = Field(min_length=1, max_length=100)
    cases_per_s: float | None = Field(default=None, ge=0, allow_inf_nan=False)


class StudyStopAnswer(BaseModel):
    stop: bool
    reason: str | None = None


class StudyFinish(Strict):
    runner: str = Field(min_length=1, max_length=100)
    state: Literal["completed", "failed"]
    reason: str | None = Field(default=None, max_length=500)
