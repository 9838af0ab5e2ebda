"""The fast batch simulator: a whole record through the coupled step kernel in a compiled loop.

``simulate(record, params)`` returns every signal at full rate and the indices J1-J6, with the
uncontrolled reference (same record, scale, dt and duration) computed once per process and cached.
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from rt_engine.core.channels import N_CHANNELS
from rt_engine.core.errors import FieldError
from rt_engine.core.hybrid import Stepper
from rt_engine.core.indices import compute_indices, reference_values
from rt_engine.core.params import SimulationParams

__all__ = ["simulate", "SimulationResult", "SimulateError", "CHUNK_STEPS", "clear_reference_cache"]

CHUNK_STEPS = 8000          # steps per compiled chunk between progress callbacks (4 s at 0.5 ms)
_REF_CACHE: OrderedDict = OrderedDict()
_REF_CACHE_SIZE = 64


class SimulateError(FieldError):
    """Bad input to :func:`simulate`."""


@dataclass
class SimulationResult:
    """One simulated run.

    Attributes
    ----------
    signals : ndarray, shape (steps + 1, N_CHANNELS)
        Sample rows, ``rt_engine.core.channels`` order, row 0 at t = 0.
    params : SimulationParams
    record_name : str
    scale : float
        The record's amplitude scale.
    dt : float
    steps : int
    wall_s : float or None
        Wall time of the stepping loop (excludes the reference run), measured with the injected
        ``clock``; None without one (the pure library reads no clock itself).
    indices : dict
        ``compute_indices`` of the run against the uncontrolled reference.
    reference : dict or None
        Indices of the uncontrolled reference run (its ``uncontrolled_peak_acc`` and
        ``uncontrolled_rms_acc`` normalise J1/J2); None with ``reference=False``.
    """

    signals: np.ndarray
    params: SimulationParams
    record_name: str
    scale: float
    dt: float
    steps: int
    wall_s: float | None
    indices: dict
    reference: dict | None


def _run(params: SimulationParams, ag: np.ndarray, progress: Callable[[float], None] | None,
         clock: Callable[[], float] | None = None):
    st = Stepper(params, ag)
    out = np.empty((st.n_steps + 1, N_CHANNELS))
    out[0] = st.initial_row
    now = clock if clock is not None else (lambda: 0.0)
    t0 = now()
    k = 0
    while k < st.n_steps:
        n = min(CHUNK_STEPS, st.n_steps - k)
        st.run(out[k + 1:k + 1 + n])
        k += n
        if progress is not None:
            progress(k / st.n_steps)
    return out, (now() - t0) if clock is not None else None


def clear_reference_cache() -> None:
    """Forget the cached uncontrolled references."""
    _REF_CACHE.clear()


def _reference(record, ag: np.ndarray, params: SimulationParams, duration) -> dict:
    key = (record.name, float(record.scale), params.dt, duration, params.k_scale, params.structure,
           hashlib.sha1(ag.tobytes()).hexdigest())
    if key in _REF_CACHE:
        _REF_CACHE.move_to_end(key)
        return dict(_REF_CACHE[key])
    unc = params.replace(controller="uncontrolled", controller_tf=None)
    sig, _ = _run(unc, ag, None)
    ref = compute_indices(sig, None, unc)
    ref.update(reference_values(sig))
    _REF_CACHE[key] = ref
    while len(_REF_CACHE) > _REF_CACHE_SIZE:
        _REF_CACHE.popitem(last=False)
    return dict(ref)


def simulate(record, params: SimulationParams | None = None, duration: float | None = None,
             progress: Callable[[float], None] | None = None, reference: bool = True,
             clock: Callable[[], float] | None = None) -> SimulationResult:
    """Simulate one virtual RTHT run of a ground-motion record.

    Parameters
    ----------
    record : GroundMotion
        From ``rt_engine.core.model.ground_motion.load_record`` (already scaled).
    params : SimulationParams, optional
        Defaults: clipped QFT, dt = 0.5 ms.
    duration : float, optional
        Simulated time in s (default the whole record; zero ground motion past its end).
    progress : callable, optional
        Called with the completed fraction (0..1] after every chunk of :data:`CHUNK_STEPS` steps.
    reference : bool
        Compute (or take from the cache) the uncontrolled reference for J1/J2.
    clock : callable, optional
        A monotonic clock in seconds (e.g. ``time.monotonic``) to time the stepping loop.

    Returns
    -------
    SimulationResult
    """
    params = params or SimulationParams()
    if not isinstance(params, SimulationParams):
        raise SimulateError("params", f"must be SimulationParams, got {type(params).__name__}")
    if not hasattr(record, "resample"):
        raise SimulateError("record", f"must be a GroundMotion, got {type(record).__name__}")
    if progress is not None and not callable(progress):
        raise SimulateError("progress", "must be callable(fraction) or None")
    ag = np.ascontiguousarray(record.resample(params.dt, duration), dtype=np.float64)
    if ag.size < 2:
        raise SimulateError("duration", f"{duration!r} s is shorter than one step of {params.dt:g} s")
    signals, wall = _run(params, ag, progress, clock)
    want_ref = reference or params.controller == "uncontrolled"
    ref = _reference(record, ag, params, duration) if want_ref else None
    ref_vals = None if ref is None else {k: ref[k] for k in ("uncontrolled_peak_acc", "uncontrolled_rms_acc")}
    indices = compute_indices(signals, ref_vals, params)
    return SimulationResult(signals=signals, params=params, record_name=record.name,
                            scale=float(record.scale), dt=params.dt, steps=signals.shape[0] - 1,
                            wall_s=wall, indices=indices,
                            reference=ref if reference else None)
