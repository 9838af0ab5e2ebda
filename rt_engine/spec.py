"""Experiment specs: validate one for a rig and prepare it for the executor (contract section 2),
and the virtual-rig prediction that the envelope check and the uncontrolled reference use."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from rt_engine.channels import N_CHANNELS
from rt_engine.rigs.base import Rig
from rt_engine.safety import EnvelopeError, Limits, envelope_violations

__all__ = ["SpecError", "PreparedRun", "prepare_run", "predict", "MODES", "SPEC_KEYS", "MAX_DURATION_S"]

MODES = ("fast", "realtime")
SPEC_KEYS = {"record", "scale", "controller", "controller_tf", "design_id", "law", "rig", "mode", "dt",
             "duration", "limits", "realism"}
MAX_DURATION_S = 600.0


class SpecError(ValueError):
    """An invalid experiment spec (docs/contracts.md section 2); names the field."""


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
        from rt_engine.indices import compute_indices

        ref = None if self.reference is None else self.reference[: len(signals)]
        return compute_indices(signals, ref, self.params)


def predict(params, ag: np.ndarray) -> np.ndarray:
    """The virtual rig's signals for ``params`` and ``ag`` (the core's compiled loop)."""
    from rt_engine.hybrid import Stepper

    st = Stepper(params, ag)
    out = np.empty((len(ag), N_CHANNELS))
    out[0] = st.initial_row
    st.run(out[1:])
    return out


def prepare_run(spec: dict, rig: Rig, record=None, envelope: bool = True,
                reference: bool = True) -> PreparedRun:
    """Validate a spec for ``rig`` and prepare it (contract section 2).

    Parameters
    ----------
    spec : dict
        The experiment spec.
    rig : Rig
        The rig it runs on: its hard limits bound ``spec["limits"]``; hardware rigs are forced to
        ``realtime`` and get the pre-run envelope check.
    record : GroundMotion, optional
        The record (from the backend's claim answer); default: ``load_record(spec["record"])``.
    envelope : bool
        Run the envelope check on hardware rigs (on the prediction with the voltage clamped to
        the rig's range, as the run will be).
    reference : bool
        Compute the uncontrolled reference that J1/J2 need (a second prediction).

    Raises
    ------
    SpecError, ParamsError, LimitsError, RecordError
        Bad input, naming the field.
    EnvelopeError
        The virtual-rig prediction exceeds the rig's limits.
    """
    from rt_engine.model.ground_motion import load_record
    from rt_engine.params import SimulationParams

    if not isinstance(spec, dict):
        raise SpecError(f"spec: must be a JSON object, got {type(spec).__name__}")
    unknown = set(spec) - SPEC_KEYS
    if unknown:
        raise SpecError(f"spec: unknown field(s) {', '.join(sorted(unknown))}")
    mode = spec.get("mode", "fast")
    if mode not in MODES:
        raise SpecError(f"mode: must be one of {', '.join(MODES)}, got {mode!r}")
    if rig.hardware:
        mode = "realtime"
    scale = spec.get("scale", 0.4)
    if record is None:
        name = spec.get("record", "elcentro")
        if not isinstance(name, str):
            raise SpecError(f"record: must be a record name or a file path here, got {name!r}")
        record = load_record(name, scale)
    elif record.scale != scale:
        record = record.with_scale(scale)
    kw = {k: spec[k] for k in ("dt", "controller", "controller_tf", "law", "realism")
          if spec.get(k) is not None}
    params = SimulationParams(scale=scale, **kw)
    limits = rig.limits.tightened(spec.get("limits") or {})
    duration = spec.get("duration")
    if duration is not None:
        if isinstance(duration, bool) or not isinstance(duration, int | float) or not duration > 0:
            raise SpecError(f"duration: must be a number > 0 or null, got {duration!r}")
    dur = float(duration) if duration is not None else record.duration   # ground at rest after the record
    if dur > MAX_DURATION_S:
        raise SpecError(f"duration: {dur:g} s is longer than the engine's maximum {MAX_DURATION_S:g} s")
    ag = record.resample(params.dt, dur)
    n_steps = len(ag) - 1
    if n_steps < 1:
        raise SpecError(f"duration: {dur:g} s is shorter than one step")
    if params.law.vmax > limits.voltage_max:   # the run clamps the voltage to the rig's range
        params = params.replace(law=dataclasses.replace(params.law, vmax=limits.voltage_max))
    env = None
    if envelope and rig.hardware:   # predicted as it will run: with the clamped voltage
        predicted = predict(params, ag)
        from rt_engine.safety import envelope_peaks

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
    from qftlab import __version__

    snapshot["software"] = {"qftlab": __version__}
    norm = dict(spec, mode=mode, rig=rig.name, record=spec.get("record", record.name))
    return PreparedRun(norm, params, record, ag, n_steps, limits, mode, snapshot, ref, env)
