"""Preparing a run for a rig: its spec (`rt_engine.core.runspec.RunSpec`, contract section 2) checked
against the rig and made ready for the executor; and the virtual-rig prediction that the envelope
check and the uncontrolled reference use."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from rt_engine import __version__
from rt_engine.core.channels import N_CHANNELS
from rt_engine.core.provenance import library_versions, run_provenance
from rt_engine.core.runspec import MAX_DURATION_S, MODES, SPEC_KEYS, RunSpec, SpecError, check_size
from rt_engine.core.safety import EnvelopeError, Limits, envelope_violations

__all__ = ["SpecError", "RunSpec", "PreparedRun", "RigInfo", "RigProfile", "prepare_run", "predict", "MODES",
           "SPEC_KEYS", "MAX_DURATION_S", "check_size"]



class RigInfo(Protocol):
    """What preparing a run needs to know of its rig: a rig driver (``rt_engine.rigs``) is one,
    and so is a `RigProfile` (the backend's check route predicts without any driver)."""

    name: str
    hardware: bool
    limits: Limits

    def describe(self) -> dict: ...


@dataclass(frozen=True)
class RigProfile:
    """A rig as data: its name, whether it is hardware, its hard limits (a `RigInfo`)."""

    name: str = "virtual"
    hardware: bool = False
    limits: Limits = field(default_factory=Limits)
    kind: str = "virtual"

    def describe(self) -> dict:
        return {"name": self.name, "kind": self.kind, "hardware": self.hardware,
                "limits": self.limits.to_dict()}


@dataclass
class PreparedRun:
    """An experiment ready to execute: effective params, ground acceleration at the loop step
    (``n_steps + 1`` values), effective limits, mode, the parameter snapshot, and the uncontrolled
    reference used by J1/J2."""

    spec: dict
    params: object   # SimulationParams
    record: object   # GroundMotion
    ag: np.ndarray
    n_steps: int
    limits: Limits
    mode: str
    snapshot: dict
    reference: np.ndarray | None = None
    envelope: dict | None = None

    def indices(self, signals: np.ndarray) -> dict:
        from rt_engine.core.indices import compute_indices

        ref = None if self.reference is None else self.reference[: len(signals)]
        return compute_indices(signals, ref, self.params)


def predict(params, ag: np.ndarray) -> np.ndarray:
    """The virtual rig's signals for ``params`` and ``ag`` (the core's compiled loop)."""
    from rt_engine.core.hybrid import Stepper

    st = Stepper(params, ag)
    out = np.empty((len(ag), N_CHANNELS))
    out[0] = st.initial_row
    st.run(out[1:])
    return out


def prepare_run(spec: dict | RunSpec, rig: RigInfo, record=None, envelope: bool = True,
                reference: bool = True) -> PreparedRun:
    """Validate a spec for ``rig`` and prepare it (contract section 2).

    Parameters
    ----------
    spec : dict or RunSpec
        The experiment spec (a dict is checked by `RunSpec.from_dict`).
    rig : RigInfo
        The rig it runs on (a driver or a `RigProfile`): its hard limits bound ``spec["limits"]``;
        hardware rigs are forced to ``realtime`` and get the pre-run envelope check.
    record : GroundMotion, optional
        The record (from the backend's claim answer); default: ``load_record(spec["record"])``.
    envelope : bool
        Run the envelope check on hardware rigs (on the prediction with the voltage clamped to
        the rig's range, as the run will be).
    reference : bool
        Compute the uncontrolled reference that J1/J2 need (a second prediction).

    Raises
    ------
    SpecError, LimitsError, RecordError
        Bad input, naming the field (``loc``).
    EnvelopeError
        The virtual-rig prediction exceeds the rig's limits.
    """
    from rt_engine.core.model.ground_motion import load_record

    rs = spec if isinstance(spec, RunSpec) else RunSpec.from_dict(spec)
    mode = "realtime" if rig.hardware else rs.mode
    if record is None:
        record = load_record(rs.record, rs.scale)
    elif record.scale != rs.scale:
        record = record.with_scale(rs.scale)
    params = rs.params()
    limits = rig.limits.tightened(rs.limits)
    dur = rs.duration if rs.duration is not None else record.duration   # ground at rest after the record
    if dur > MAX_DURATION_S:
        raise SpecError("duration", f"{dur:g} s is longer than the engine's maximum {MAX_DURATION_S:g} s")
    check_size(params.dt, dur)   # before the record is resampled: nothing too big is allocated
    ag = record.resample(params.dt, dur)
    n_steps = len(ag) - 1
    if n_steps < 1:
        raise SpecError("duration", f"{dur:g} s is shorter than one step")
    if params.law.vmax > limits.voltage_max:   # the run clamps the voltage to the rig's range
        params = params.replace(law=dataclasses.replace(params.law, vmax=limits.voltage_max))
    env = None
    if envelope and rig.hardware:   # predicted as it will run: with the clamped voltage
        predicted = predict(params, ag)
        from rt_engine.core.safety import envelope_peaks

        env = envelope_peaks(predicted)
        bad = envelope_violations(predicted, limits)
        if bad:
            raise EnvelopeError(bad)
    ref = predict(params.replace(controller="uncontrolled"), ag) if reference else None
    snapshot = params.snapshot()
    snapshot["limits"] = limits.to_dict()
    snapshot["rig"] = rig.describe()
    snapshot["record"] = {"name": record.name, "dt": record.dt, "scale": record.scale,
                          "source": record.source, "duration": dur}
    norm = dict(rs.to_dict(), mode=mode, rig=rig.name)
    if isinstance(spec, Mapping) and "record" not in spec:   # the record handed over names it
        norm["record"] = record.name
    snapshot["software"] = {"qftlab": __version__, **library_versions()}   # the engine adds git_commit
    snapshot["provenance"] = run_provenance(norm, record.accel_g, ag, snapshot)
    return PreparedRun(norm, params, record, ag, n_steps, limits, mode, snapshot, ref, env)
