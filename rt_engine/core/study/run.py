"""Running one case of a study: the compiled whole-run kernel, reduced to its indices.

A `CaseRunner` holds what cases of one study share (records, resampled ground motions, the
uncontrolled references J1/J2 need, the envelope limits) and turns a case into a result dict::

    {"index", "group", "sample", "status": "ok" | "tripped" | "failed", "reason",
     "indices": {J1..J6, tracking_*, stroke_m, force_n, velocity_mps, voltage_max, drift_m,
                 uncontrolled_peak_acc, uncontrolled_rms_acc},
     "violations": [...], "varied": {...}, "record", "duration", "params": {...}}

``tripped``: the virtual-rig run would have exceeded the envelope limits (a paced run would have
been aborted there; the study runs the whole record and reports the peaks). ``failed``: the
parameters were refused or the run diverged (a NaN/inf row); the reason says which. Neither
raises: a bad case never stops a study.

The uncontrolled reference is the same building (``structure``, ``k_scale``) under the same
record, scale, step and duration: J1 < 1 means the damper helps *this* plant.
"""

from __future__ import annotations

import math
from collections import OrderedDict

import numpy as np

from rt_engine.core.indices import time_delay
from rt_engine.core.params import SimulationParams
from rt_engine.core.safety import Limits, peak_violations
from rt_engine.core.spec import MAX_DURATION_S
from rt_engine.core.study import kernel as K
from rt_engine.core.study.cases import Case, resolve_case
from rt_engine.core.study.spec import INDEX_NAMES, parse_study

__all__ = ["CaseRunner", "run_case", "RESULT_INDEX_KEYS", "indices_of", "indices_agree"]

RESULT_INDEX_KEYS = INDEX_NAMES + ("uncontrolled_peak_acc", "uncontrolled_rms_acc")
_CACHE = 64


def _lru_get(cache: OrderedDict, key, make):
    if key in cache:
        cache.move_to_end(key)
        return cache[key]
    value = cache[key] = make()
    while len(cache) > _CACHE:
        cache.popitem(last=False)
    return value


def indices_of(red: K.Reduced, ref: tuple[float, float] | None, params: SimulationParams,
               weight_n: float | None = None) -> dict:
    """J1-J6, tracking and envelope peaks from a reduced run (``compute_indices``' definitions);
    ``weight_n``: the building's weight if known (else ``params.building().weight``)."""
    a = red.acc
    unc = params.controller == "uncontrolled"
    weight = params.building().weight if weight_n is None and not unc else weight_n
    peak = max(a[K.A_PEAK], a[K.A_PEAK + 1], a[K.A_PEAK + 2])
    rms = max(red.rms(K.A_SQ), red.rms(K.A_SQ + 1), red.rms(K.A_SQ + 2))
    if ref is None and unc:
        ref = (peak, rms)
    out = {
        "J1": None, "J2": None, "J3": float(a[K.X1_PEAK] * 100.0), "J4": float(a[K.A_PEAK]),
        "J5": 0.0 if unc else float(a[K.F_PEAK] / weight),
        "J6": 0.0 if unc else red.rms(K.FD_SQ),
        "tracking_delay_ms": None, "tracking_rms_pct": None, "tracking_peak_pct": None,
        "stroke_m": float(a[K.XP_PEAK]), "force_n": float(a[K.FD_PEAK]), "velocity_mps": float(a[K.VP_PEAK]),
        "voltage_max": float(a[K.V_MAX]), "drift_m": float(a[K.DRIFT]),
        "uncontrolled_peak_acc": None, "uncontrolled_rms_acc": None,
    }
    if ref is not None:
        out["J1"] = float(peak / ref[0]) if ref[0] > 0 else None
        out["J2"] = float(rms / ref[1]) if ref[1] > 0 else None
        out["uncontrolled_peak_acc"], out["uncontrolled_rms_acc"] = float(ref[0]), float(ref[1])
    if not unc and a[K.D_SQ] > 0:
        delay = time_delay(red.xpd, red.xpm, red.dt)
        out["tracking_delay_ms"] = None if delay is None else delay * 1e3
        out["tracking_rms_pct"] = float(100.0 * math.sqrt(a[K.E_SQ] / a[K.D_SQ]))
        out["tracking_peak_pct"] = float(100.0 * a[K.E_PEAK] / a[K.D_PEAK])
    return out


class CaseRunner:
    """Runs the cases of one study (one per worker process; its caches are per process).

    Parameters
    ----------
    spec : StudySpec or dict
    records : dict, optional
        Record name -> ``GroundMotion`` (any scale) for records that are not built-in or files
        (the backend's uploads). Others are loaded with ``load_record``.
    """

    def __init__(self, spec, records: dict | None = None):
        self.spec = parse_study(spec)
        self.records = dict(records or {})
        lim = self.spec.envelope_limits
        self.limits = Limits.from_dict(lim) if lim is not None else Limits().tightened(
            self.spec.base.get("limits") or {})
        self._ag: OrderedDict = OrderedDict()
        self._ref: OrderedDict = OrderedDict()
        self._weight: OrderedDict = OrderedDict()
        self._buf = (np.empty(0), np.empty(0))

    def _record(self, name: str):
        if name not in self.records:
            from rt_engine.core.model.ground_motion import load_record

            self.records[name] = load_record(name)
        return self.records[name]

    def ground(self, case: Case, params: SimulationParams) -> np.ndarray:
        """The case's ground acceleration at its step (cached), as ``prepare_run`` makes it."""
        def make():
            rec = self._record(case.record).with_scale(params.scale)
            dur = rec.duration if case.duration is None else float(case.duration)
            if not 0 < dur <= MAX_DURATION_S:
                raise ValueError(f"duration: {dur:g} s is outside (0, {MAX_DURATION_S:g}] s")
            ag = np.ascontiguousarray(rec.resample(params.dt, dur))
            if ag.size < 2:
                raise ValueError(f"duration: {dur:g} s is shorter than one step")
            ag.setflags(write=False)
            return ag
        return _lru_get(self._ag, (case.record, params.scale, params.dt, case.duration), make)

    def reference(self, case: Case, params: SimulationParams, ag: np.ndarray) -> tuple[float, float]:
        """(peak, RMS) absolute floor acceleration of the uncontrolled same building (cached)."""
        def make():
            unc = params.replace(controller="uncontrolled", controller_tf=None)
            red = self._reduce(unc, ag)
            if red.bad_step is not None:
                raise FloatingPointError(f"the uncontrolled reference diverged at step {red.bad_step}")
            return (max(red.acc[K.A_PEAK:K.A_PEAK + 3]),
                    max(red.rms(K.A_SQ), red.rms(K.A_SQ + 1), red.rms(K.A_SQ + 2)))
        key = (case.record, params.scale, params.dt, case.duration, params.k_scale, params.structure)
        return _lru_get(self._ref, key, make)

    def _reduce(self, params: SimulationParams, ag: np.ndarray) -> K.Reduced:
        n = ag.size
        if self._buf[0].shape[0] < n:
            self._buf = (np.empty(n), np.empty(n))
        return K.run_reduced(params, ag, *self._buf)

    def params_of(self, case: Case) -> SimulationParams:
        """The case's checked parameters, the voltage range clamped to the limits as a run's is."""
        params = SimulationParams.from_dict(case.params)
        if params.law.vmax > self.limits.voltage_max:
            import dataclasses

            params = params.replace(law=dataclasses.replace(params.law, vmax=self.limits.voltage_max))
        return params

    def run(self, case) -> dict:
        """The result dict of one case (module docstring); never raises for a bad case."""
        if not isinstance(case, Case):
            case = resolve_case(self.spec, case)
        out = {"index": case.index, "group": case.group, "sample": case.sample, "status": "ok",
               "reason": None, "indices": {}, "violations": [], "varied": case.varied,
               "record": case.record, "duration": case.duration, "params": case.params}
        try:
            params = self.params_of(case)
            ag = self.ground(case, params)
            ref = self.reference(case, params, ag)
            red = self._reduce(params, ag)
        except (ValueError, TypeError, ArithmeticError) as exc:
            out.update(status="failed", reason=f"{type(exc).__name__}: {exc}"[:500])
            return out
        if red.bad_step is not None:
            k = red.bad_step
            out.update(status="failed", reason=f"diverged: non-finite state at step {k} "
                                               f"(t = {k * params.dt:.4f} s)")
            return out
        weight = _lru_get(self._weight, (params.k_scale, params.structure), lambda: params.building().weight)
        out["indices"] = indices_of(red, ref, params, weight)
        violations = peak_violations(out["indices"], self.limits)
        if violations:
            out.update(status="tripped", violations=violations, reason="; ".join(violations)[:500])
        return out


    def signals(self, case) -> tuple[np.ndarray, dict]:
        """The case's full sample rows (the batch simulator's path, ``Stepper.run``) and their
        indices by the paced engine's definitions (``compute_indices`` + ``envelope_peaks``,
        against the same uncontrolled reference as :meth:`run`).

        Raises
        ------
        ValueError, ArithmeticError
            The case failed (see :meth:`run`'s reason): it has no signals to show.
        """
        from rt_engine.core.channels import N_CHANNELS
        from rt_engine.core.hybrid import Stepper
        from rt_engine.core.indices import compute_indices
        from rt_engine.core.safety import envelope_peaks

        if not isinstance(case, Case):
            case = resolve_case(self.spec, case)
        params = self.params_of(case)
        ag = self.ground(case, params)
        ref = self.reference(case, params, ag)
        st = Stepper(params, ag)
        rows = np.empty((st.n_steps + 1, N_CHANNELS))
        rows[0] = st.initial_row
        st.run(rows[1:])
        if not np.isfinite(rows).all():
            raise FloatingPointError("diverged: the signals contain NaN/inf")
        ref_d = {"uncontrolled_peak_acc": ref[0], "uncontrolled_rms_acc": ref[1]}
        ind = compute_indices(rows, ref_d, params)
        ind.update(envelope_peaks(rows))
        return rows, {k: ind.get(k) for k in RESULT_INDEX_KEYS}


def indices_agree(a: dict, b: dict, rtol: float = 1e-9) -> tuple[bool, float]:
    """Whether two index dicts agree (same None-ness, relative difference <= ``rtol``) and the
    largest relative difference found."""
    worst = 0.0
    for k in RESULT_INDEX_KEYS:
        x, y = a.get(k), b.get(k)
        if (x is None) != (y is None):
            return False, math.inf
        if x is None:
            continue
        d = abs(x - y) / max(abs(x), abs(y), 1e-300) if x != y else 0.0
        worst = max(worst, d)
    return worst <= rtol, worst


def run_case(spec, index: int, records: dict | None = None) -> dict:
    """Run case ``index`` of ``spec`` alone (a fresh `CaseRunner`); see :class:`CaseRunner.run`."""
    return CaseRunner(spec, records).run(index)
