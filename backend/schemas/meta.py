"""What the browser would otherwise re-derive: the core's controllers, modes, limit keys, peak
keys, channels and the spec's numeric bounds (``GET /api/v1/meta``)."""

from __future__ import annotations

from pydantic import BaseModel, Field


class ControllerInfo(BaseModel):
    name: str
    label: str
    qft: bool = Field(description="a QFT law: takes a controller_tf or a saved design")
    damper: bool = Field(True, description="the damper is attached (uncontrolled: no damper, rig channels 0)")


class LimitKeyInfo(BaseModel):
    key: str
    unit: str = Field(description="SI unit of the value")
    label: str
    lower: bool = Field(description="a lower bound: tighter means higher (voltage_min)")
    peak: str | None = Field(description="short name of the envelope peak checked against it, if any")
    shown_factor: float = Field(description="messages show value x shown_factor in shown_unit")
    shown_unit: str


class ChannelInfo(BaseModel):
    name: str
    unit: str
    description: str


class Bounds(BaseModel):
    default: float | None
    exclusive_min: float
    max: float


class MetaPublic(BaseModel):
    controllers: list[ControllerInfo] = Field(description="rt_engine.core.control.laws.CONTROLLERS, in order")
    modes: list[str]
    limit_keys: list[LimitKeyInfo] = Field(description="rt_engine.core.safety.Limits fields, in order")
    peak_keys: list[str] = Field(description="keys of the envelope check's peaks")
    channels: list[ChannelInfo] = Field(description="the sample row's channels, in order")
    scale: Bounds
    dt: Bounds
    dt_rk4_limit: float = Field(description="the model's RK4 stability limit, s: dt must be below it")
    duration: Bounds
    defaults: dict = Field(description="a run spec of every default (rt_engine.core.runspec.RunSpec)")
