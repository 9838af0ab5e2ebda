"""The experiment request (contracts.md §2) and the envelope check's answer.

The run spec's fields, defaults, bounds and checks are the core's (`rt_engine.core.runspec.RunSpec`,
one owner): `ExperimentCreate` hands them to ``RunSpec.from_dict`` and reports its errors with the
field locations the core gives (``SpecError.errors``: ``loc``/``msg`` as data). Only what the web
alone has is checked here: a record by upload id, a batch (records x controllers), a name and a
priority, and that a saved design and a ``controller_tf`` are not both given.
"""

from __future__ import annotations

import math
from typing import Any

from pydantic import BaseModel, Field, PrivateAttr, ValidationError, field_validator, model_validator
from pydantic_core import InitErrorDetails, PydanticCustomError

from backend.schemas.common import Strict
from rt_engine.core.model.ground_motion import DEFAULT_RECORD
from rt_engine.core.runspec import SPEC_KEYS, RunSpec, SpecError

_CORE_SCHEMA = RunSpec.json_schema()["properties"]
MAX_RECORD_NAME = 100   # the records table's name column
MAX_BATCH_RUNS = 500


def _validation_error(errors) -> ValidationError:
    """Core field errors (``loc``, ``msg``) as pydantic's: FastAPI answers them as 422s."""
    return ValidationError.from_exception_data("ExperimentCreate", [
        InitErrorDetails(type=PydanticCustomError("value_error", "{msg}", {"msg": e.msg}), loc=e.loc,
                         input=None) for e in errors])


class UploadRef(Strict):
    upload_id: int = Field(ge=1, le=2**31 - 1)


class Batch(Strict):
    records: list[str | UploadRef] = Field(default_factory=list, max_length=100)
    controllers: list[str] = Field(default_factory=list, max_length=5,
                                   description="controller names (rt_engine.core.control.laws.CONTROLLERS)")


def _core_schema(schema: dict) -> None:
    """The spec fields' JSON Schema: the core's (`RunSpec.json_schema`)."""
    props = schema.get("properties", {})
    for name, core in _CORE_SCHEMA.items():
        if name in props and name != "record":
            props[name] = {"title": props[name].get("title", name), **core}


class ExperimentCreate(Strict):
    """One experiment: its run spec (the core's `RunSpec` fields) becomes one queued run; a batch
    makes records x controllers runs of it, grouped."""

    model_config = {**Strict.model_config, "json_schema_extra": _core_schema}

    # web only: a record may be an upload, by id
    record: str | UploadRef = Field(default=DEFAULT_RECORD, description="built-in or uploaded record name, "
                                    "or {\"upload_id\": id}")
    # the run spec: any JSON here, checked by the core (`_run_spec`); the API document shows the
    # core's types, defaults and bounds (`_core_schema`)
    scale: Any = None
    controller: Any = None
    controller_tf: Any = None
    design_id: Any = None
    law: Any = None
    rig: Any = None
    mode: Any = None
    dt: Any = None
    duration: Any = None
    limits: Any = None
    realism: Any = None
    # web only
    name: str = Field(default="", max_length=200)
    priority: int = Field(default=0, ge=-1000, le=1000)
    batch: Batch | None = None
    _spec: RunSpec = PrivateAttr()

    @field_validator("record")
    @classmethod
    def _record_name(cls, v):
        if isinstance(v, str) and not (0 < len(v) <= MAX_RECORD_NAME):
            raise ValueError(f"record name must be 1..{MAX_RECORD_NAME} characters")
        return v

    @model_validator(mode="after")
    def _run_spec(self) -> ExperimentCreate:
        """The core checks the spec (every field given; the rest are its defaults)."""
        given = {k: getattr(self, k) for k in self.model_fields_set & SPEC_KEYS}
        if not isinstance(self.record, str):
            given.pop("record", None)   # an upload: resolved to its name when planned
        try:
            spec = RunSpec.from_dict(given)
        except SpecError as exc:
            raise _validation_error(exc.errors) from None
        if spec.controller_tf is not None and spec.design_id is not None:
            raise _validation_error([SpecError("design_id", "give controller_tf or design_id, not both")])
        bad = []
        for i, ctrl in enumerate(self.batch.controllers if self.batch else ()):
            try:
                spec.with_controller(ctrl)
            except SpecError as exc:
                bad += [SpecError(("batch", "controllers", i), e.msg) for e in exc.errors]
        if bad:
            raise _validation_error(bad)
        if self.batch is not None:
            n = max(1, len(self.batch.records)) * max(1, len(self.batch.controllers))
            if n > MAX_BATCH_RUNS:
                raise ValueError(f"batch: {n} runs, at most {MAX_BATCH_RUNS}")
        self._spec = spec
        return self

    @property
    def spec(self) -> RunSpec:
        """The run spec, checked by the core (for an uploaded record: ``record`` is the default
        until planned)."""
        return self._spec

    def request_json(self) -> dict:
        """The request as stored with its experiment: the spec with the core's defaults filled,
        and the web's fields."""
        web = self.model_dump(mode="json", include={"record", "name", "priority", "batch"})
        return {**self._spec.to_dict(), **web}


class ExperimentPublic(BaseModel):
    id: int
    name: str
    run_ids: list[int]
    notes: str = ""
    tags: list[str] = Field(default_factory=list)


class EnvelopePeaks(BaseModel):
    """Peaks of the predicted run (``rt_engine.core.safety.envelope_peaks``); null if not finite."""

    stroke_m: float | None = Field(description="max |piston stroke|, m")
    force_n: float | None = Field(description="max |damper force|, N")
    velocity_mps: float | None = Field(description="max |piston velocity|, m/s")
    voltage_max: float | None = Field(description="max commanded voltage, V")
    drift_m: float | None = Field(description="max |interstory drift| of any floor, m")


class RunCheck(BaseModel):
    """The envelope check of one run an experiment would queue."""

    ok: bool = Field(description="no violation: the prediction stays inside the effective limits")
    queueable: bool = Field(description="POST /experiments accepts it (hardware runs only when ok)")
    rig: str
    hardware: bool
    record: str | None
    controller: str | None
    n_steps: int = Field(description="steps predicted (for a batch: over all runs)")
    limits: dict[str, float] = Field(description="effective limits: the rig's hard limits tightened by "
                                     "the lab's and the spec's")
    peaks: EnvelopePeaks
    violations: list[str]


class ExperimentCheck(RunCheck):
    """The answer of POST /experiments/check: for one run, that run's check (``runs`` holds it once);
    for a batch, ``runs`` has one check per run and the top level sums them up (ok only if every
    run is, record/controller null, peaks the per-key maximum, violations prefixed ``record/controller:``)."""

    runs: list[RunCheck]


def tf_to_json(tf: dict | None) -> dict | None:
    """Normalise a controller TF (a design's): complex numbers as [re, im]."""
    if tf is None:
        return None
    d = dict(tf)

    def c(z):
        if isinstance(z, list | tuple):
            return [float(z[0]), float(z[1])]
        if isinstance(z, complex):
            return [z.real, z.imag]
        return [float(z), 0.0]

    out = {"gain": float(d["gain"]), "zeros": [c(z) for z in d.get("zeros", [])],
           "poles": [c(p) for p in d.get("poles", [])]}
    if not all(math.isfinite(x) for z in out["zeros"] + out["poles"] for x in z):
        raise ValueError("controller_tf: non-finite zero or pole")
    return out
