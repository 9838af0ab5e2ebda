"""Per-step timing telemetry of a run: compute time, lateness against the absolute deadline, and
(network rigs) the command/measurement round trip; summarised as log-spaced histograms,
percentiles, missed deadlines and the worst step.

Recording is allocation-free: preallocated int64 arrays indexed by step.
"""

from __future__ import annotations

import numpy as np

__all__ = ["StepTelemetry", "HIST_EDGES_US", "summarise"]

# log-spaced bin edges in microseconds: 0.1 us .. 1 s, 10 bins per decade, plus overflow
HIST_EDGES_US = np.concatenate([[0.0], np.logspace(-1, 6, 71)])
PERCENTILES = (50, 90, 99, 99.9)


def summarise(values_ns: np.ndarray) -> dict:
    """Histogram and percentiles of a series of durations in nanoseconds.

    Returns
    -------
    dict
        ``{"n", "p50_us", "p90_us", "p99_us", "p99.9_us", "max_us", "mean_us",
        "hist": {"edges_us": [...], "counts": [...]}}`` (counts has one more entry than edges-1:
        the last counts values beyond the last edge). Empty input gives ``n = 0`` and nulls.
    """
    v = np.asarray(values_ns, dtype=np.float64) / 1e3
    out: dict = {"n": int(v.size)}
    if v.size == 0:
        out.update({f"p{p}_us": None for p in PERCENTILES})
        out.update(max_us=None, mean_us=None, hist=None)
        return out
    for p, q in zip(PERCENTILES, np.percentile(v, PERCENTILES), strict=True):
        out[f"p{p}_us"] = round(float(q), 3)
    out["max_us"] = round(float(v.max()), 3)
    out["mean_us"] = round(float(v.mean()), 3)
    counts, _ = np.histogram(np.clip(v, 0, None), bins=HIST_EDGES_US)
    over = int(np.count_nonzero(v > HIST_EDGES_US[-1]))
    out["hist"] = {"edges_us": [round(float(e), 4) for e in HIST_EDGES_US],
                   "counts": [int(c) for c in counts] + [over]}
    return out


class StepTelemetry:
    """Preallocated per-step timing record.

    Parameters
    ----------
    n_steps : int
        Number of loop steps of the run.
    ts_ns : int
        Loop step in nanoseconds (a step is a missed deadline when its lateness exceeds it).
    paced : bool
        Whether the run is paced (realtime); lateness is only meaningful then.
    """

    def __init__(self, n_steps: int, ts_ns: int, paced: bool):
        self.ts_ns = int(ts_ns)
        self.paced = bool(paced)
        self.compute_ns = np.zeros(n_steps, dtype=np.int64)
        self.late_ns = np.zeros(n_steps, dtype=np.int64)
        self.rtt_ns = np.full(n_steps, -1, dtype=np.int64)
        self.n = 0  # steps recorded

    def record(self, i: int, late_ns: int, compute_ns: int) -> None:
        """Record step ``i`` (0-based loop step)."""
        self.late_ns[i] = late_ns
        self.compute_ns[i] = compute_ns
        self.n = i + 1

    def summary(self, dt: float) -> dict:
        """The JSON-serialisable telemetry stored with the run."""
        n = self.n
        comp = self.compute_ns[:n]
        out = {"steps": n, "ts_us": self.ts_ns / 1e3, "paced": self.paced, "compute": summarise(comp)}
        if self.paced and n:
            late = self.late_ns[:n]
            w = int(np.argmax(late))
            out["lateness"] = summarise(late)
            out["missed_deadlines"] = int(np.count_nonzero(late > self.ts_ns))
            out["worst_step"] = {"step": w + 1, "t": round((w + 1) * dt, 9),
                                 "lateness_us": float(late[w]) / 1e3, "compute_us": float(comp[w]) / 1e3}
        else:
            w = int(np.argmax(comp)) if n else 0
            out["lateness"] = None
            out["missed_deadlines"] = 0 if self.paced else None
            out["worst_step"] = ({"step": w + 1, "t": round((w + 1) * dt, 9), "lateness_us": None,
                                  "compute_us": float(comp[w]) / 1e3} if n else None)
        rtt = self.rtt_ns[:n]
        rtt = rtt[rtt >= 0]
        out["rtt"] = summarise(rtt) if rtt.size else None
        return out
