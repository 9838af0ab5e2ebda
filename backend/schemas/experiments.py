"""The experiment spec (contracts.md §2) and batches of it."""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import BaseModel, Field, field_validator, model_validator

from backend.schemas.common import Strict
from rt_engine.spec import MAX_DURATION_S  # the engine's own limit: one definition

CONTROLLERS = ("uncontrolled", "passive-off", "passive-on", "clipped-qft", "model-qft")
ControllerName = Literal["uncontrolled", "passive-off", "passive-on", "clipped-qft", "model-qft"]
FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]
# a complex number: a real, or [re, im]
ComplexIn = FiniteFloat | Annotated[list[FiniteFloat], Field(min_length=2, max_length=2)]
MAX_DT = 1e-2   # coarse bound; the RK4 stability limit (~8.9e-4 s, MODEL.md) is checked by rt_engine.params


class UploadRef(Strict):
    upload_id: int = Field(ge=1, le=2**31 - 1)


class ControllerTF(Strict):
    gain: FiniteFloat
    zeros: list[ComplexIn] = Field(default_factory=list, max_length=50)
    poles: list[ComplexIn] = Field(default_factory=list, max_length=50)

    @model_validator(mode="after")
    def _proper(self) -> ControllerTF:
        if len(self.zeros) > len(self.poles):
            raise ValueError("controller_tf: more zeros than poles (improper controller)")
        return self


class Law(Strict):
    sc: float = Field(default=175.1, gt=0, allow_inf_nan=False)
    feedback_sign: Literal[-1, 1] = -1
    coupling: bool = True


class Realism(Strict):
    lvdt_noise_m: float = Field(default=0.0, ge=0, le=1.0, allow_inf_nan=False)
    loadcell_noise_n: float = Field(default=0.0, ge=0, le=1e6, allow_inf_nan=False)
    adc_bits: int | None = Field(default=None, ge=2, le=32)
    extra_delay_steps: int = Field(default=0, ge=0, le=10000)


class ExperimentSpec(Strict):
    """One experiment: becomes one queued run."""

    record: str | UploadRef = Field(default="elcentro", description="built-in or uploaded record name, "
                                    "or {\"upload_id\": id}")
    scale: float = Field(default=0.4, gt=0, le=100, allow_inf_nan=False)
    controller: ControllerName = "clipped-qft"
    controller_tf: ControllerTF | None = None
    design_id: int | None = Field(default=None, ge=1, le=2**31 - 1)
    law: Law = Field(default_factory=Law)
    rig: str = Field(default="virtual", min_length=1, max_length=100)
    mode: Literal["fast", "realtime"] = "fast"
    dt: float = Field(default=5e-4, gt=0, le=MAX_DT, allow_inf_nan=False,
                      description="loop step, s (must be below the RK4 stability limit, ~8.9e-4)")
    duration: float | None = Field(default=None, gt=0, le=MAX_DURATION_S, allow_inf_nan=False)
    limits: dict[str, FiniteFloat] = Field(default_factory=dict, max_length=50)
    realism: Realism = Field(default_factory=Realism)

    @field_validator("record")
    @classmethod
    def _record_name(cls, v):
        if isinstance(v, str) and not (0 < len(v) <= 100):
            raise ValueError("record name must be 1..100 characters")
        return v

    @model_validator(mode="after")
    def _one_controller_source(self) -> ExperimentSpec:
        if self.controller_tf is not None and self.design_id is not None:
            raise ValueError("give controller_tf or design_id, not both")
        has_tf = self.controller_tf is not None or self.design_id is not None
        if has_tf and not self.controller.endswith("qft"):
            raise ValueError(f"controller_tf/design_id need a QFT controller, not {self.controller!r}")
        return self


class Batch(Strict):
    records: list[str | UploadRef] = Field(default_factory=list, max_length=100)
    controllers: list[ControllerName] = Field(default_factory=list, max_length=5)


class ExperimentCreate(ExperimentSpec):
    """A spec, optionally with a batch: records x controllers, one run each, grouped."""

    name: str = Field(default="", max_length=200)
    priority: int = Field(default=0, ge=-1000, le=1000)
    batch: Batch | None = None

    @model_validator(mode="after")
    def _batch_size(self) -> ExperimentCreate:
        if self.batch is not None:
            n = max(1, len(self.batch.records)) * max(1, len(self.batch.controllers))
            if n > 500:
                raise ValueError(f"batch: {n} runs, at most 500")
        return self


class ExperimentPublic(BaseModel):
    id: int
    name: str
    run_ids: list[int]


class EnvelopePeaks(BaseModel):
    """Peaks of the predicted run (``rt_engine.safety.envelope_peaks``); null if not finite."""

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


def tf_to_json(tf: ControllerTF | dict | None) -> dict | None:
    """Normalise a controller TF: complex numbers as [re, im]."""
    if tf is None:
        return None
    d = tf.model_dump() if isinstance(tf, ControllerTF) else dict(tf)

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
