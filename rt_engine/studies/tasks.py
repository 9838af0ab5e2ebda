"""What a Dask worker executes: a batch of cases of one study, with per-process caches.

Functions here are imported by reference on the workers (``rt_engine.studies.tasks.run_batch``);
a worker keeps one `CaseRunner` per study (its records, resampled ground motions and uncontrolled
references), and loads the compiled kernels once (``warm``; numba's on-disk cache makes that a
load, not a compile, after the first process).
"""

from __future__ import annotations

import hashlib
import json
import os
from collections import OrderedDict

__all__ = ["run_batch", "warm", "spec_key", "worker_info", "lower_priority", "PRIORITIES"]

_RUNNERS: OrderedDict = OrderedDict()
_WARM = False
_PRIORITY: str | None = None
PRIORITIES = ("normal", "nice", "idle")


def lower_priority(policy: str | None) -> str:
    """Put this worker process below the paced engine loop (the study runner's default: a study on
    the same host must not make a paced run miss deadlines).

    ``idle``: Linux ``SCHED_IDLE`` -- the process runs only on CPU time no normal-priority task
    wants (the engine loop, at nice 0, preempts it at once); where that is refused, nice 19.
    ``nice``: nice 19 (a weight ~1/70 of a nice-0 task's). ``normal`` / None: unchanged. A lower
    priority is never raised back (an unprivileged process cannot). Returns what holds now.
    """
    global _PRIORITY
    if policy in (None, "normal"):
        return _PRIORITY or "normal"
    if policy not in PRIORITIES:
        raise ValueError(f"priority: one of {', '.join(PRIORITIES)}, got {policy!r}")
    if _PRIORITY == "idle" or _PRIORITY == policy:
        return _PRIORITY
    if policy == "idle" and hasattr(os, "SCHED_IDLE"):
        try:
            os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
            _PRIORITY = "idle"
            return _PRIORITY
        except OSError:
            pass
    try:
        os.nice(max(0, 19 - os.nice(0)))
    except OSError:
        return _PRIORITY or "normal"
    _PRIORITY = "nice"
    return _PRIORITY


def current_priority() -> dict:
    """This process's scheduling policy and niceness (for reports and tests)."""
    pol = os.sched_getscheduler(0) if hasattr(os, "sched_getscheduler") else None
    return {"pid": os.getpid(), "idle": pol == getattr(os, "SCHED_IDLE", -1), "nice": os.nice(0)}


def spec_key(spec: dict) -> str:
    """A stable key of a study spec (its canonical JSON)."""
    return hashlib.sha1(json.dumps(spec, sort_keys=True, default=str).encode()).hexdigest()


def warm(priority: str | None = None) -> int:
    """Load (or compile) the numba kernels a case needs in this process (at ``priority``, see
    `lower_priority`); returns the pid."""
    global _WARM
    lower_priority(priority)
    if not _WARM:
        import numpy as np

        from rt_engine.core.params import SimulationParams
        from rt_engine.core.study.kernel import run_reduced

        for c in ("uncontrolled", "clipped-qft"):
            run_reduced(SimulationParams(controller=c), np.zeros(4))
        _WARM = True
    return os.getpid()


def worker_info() -> dict:
    """pid, peak RSS (bytes) and CPU seconds (user + system) of this worker process."""
    import resource

    ru = resource.getrusage(resource.RUSAGE_SELF)
    return {"pid": os.getpid(), "max_rss": ru.ru_maxrss * 1024, "cpu_s": ru.ru_utime + ru.ru_stime}


def _runner(spec: dict, records: dict | None):
    from rt_engine.core.study.run import CaseRunner

    key = spec_key(spec)
    if key in _RUNNERS:
        _RUNNERS.move_to_end(key)
        return _RUNNERS[key]
    r = _RUNNERS[key] = CaseRunner(spec, _records(records))
    while len(_RUNNERS) > 4:
        _RUNNERS.popitem(last=False)
    return r


def _records(records: dict | None) -> dict:
    from rt_engine.core.model.ground_motion import GroundMotion

    out = {}
    for name, r in (records or {}).items():
        out[name] = r if isinstance(r, GroundMotion) else GroundMotion(
            r["name"], r["dt"], r["accel_g"], 0.4, r.get("source", ""))
    return out


def run_batch(spec: dict, indices: list[int], records: dict | None = None,
              priority: str | None = None) -> list[dict]:
    """Run cases ``indices`` of ``spec``; one result dict per case (``CaseRunner.run``)."""
    warm(priority)
    runner = _runner(spec, records)
    return [runner.run(int(i)) for i in indices]
