"""Cases of a study on a Dask cluster: batched into tasks, a bounded number in flight, results
handed to a sink as each batch completes.

Reliability: a task whose worker dies is rescheduled by the Dask scheduler itself (up to
``distributed.scheduler.allowed-failures`` deaths); if it still fails (``KilledWorker`` or any
other error) its cases are retried once each on their own, and a case that fails alone is
reported as a failed case with the reason -- a study never stops for one case. Results may
arrive twice (a task rerun after its result was already sent); the sink must be idempotent by
case index (the backend's store is, and ``collect`` below is).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

__all__ = ["BatchScheduler", "StudyOutcome", "choose_batch_size", "MAX_BATCH"]

MAX_BATCH = 16         # ~0.3-0.4 s of work per task at ~20-25 ms a case (benchmarks/bench_study.py)
TASKS_PER_WORKER = 3   # in flight per worker: one running, two queued (no idle gap between tasks)


def choose_batch_size(n_cases: int, n_workers: int) -> int:
    """Cases per task: up to `MAX_BATCH`, fewer when a study is small (every worker gets work)."""
    return max(1, min(MAX_BATCH, math.ceil(n_cases / max(1, 4 * n_workers))))


@dataclass
class StudyOutcome:
    """How a scheduled run ended: cases handed to the sink, failed among them, stopped early."""

    done: int = 0
    failed: int = 0
    tripped: int = 0
    stopped: bool = False
    wall_s: float = 0.0
    retried_tasks: int = 0
    seen: set = field(default_factory=set, repr=False)


def _failed(spec_index_reason: tuple[int, str]) -> dict:
    index, reason = spec_index_reason
    return {"index": index, "status": "failed", "reason": reason[:500], "indices": {}, "violations": []}


class BatchScheduler:
    """Runs the given cases of a study on ``cluster`` (an ``rt_engine.studies.cluster.Cluster``).

    Parameters
    ----------
    cluster : Cluster
    batch_size : int, optional
        Cases per task (default `choose_batch_size`).
    clock : callable
        Monotonic clock for the wall time.
    """

    def __init__(self, cluster, batch_size: int | None = None, clock: Callable[[], float] = time.monotonic):
        self.cluster, self.batch_size, self.clock = cluster, batch_size, clock

    def run(self, spec: dict, todo: list[int], sink: Callable[[list[dict]], bool | None],
            records: dict | None = None, stop: Callable[[], bool] | None = None) -> StudyOutcome:
        """Run cases ``todo`` of ``spec`` (normalised JSON); ``sink(results)`` per completed batch.

        ``sink`` returning True, or ``stop()`` becoming true, cancels what is still queued.
        Failed cases (parameters refused, diverged) come back as results like any other.
        """
        from distributed import as_completed

        from rt_engine.core.study import parse_study
        from rt_engine.core.study.cases import resolve_case
        from rt_engine.studies import tasks

        client = self.cluster.client
        out = StudyOutcome()
        t0 = self.clock()
        n_workers = max(1, self.cluster.n_workers())
        size = self.batch_size or choose_batch_size(len(todo), n_workers)
        # plant-major order: a batch holds one sample's cases across the grid (same building, so one
        # uncontrolled reference serves them all in the worker's cache)
        n_samples = parse_study(spec).n_samples
        todo = sorted(todo, key=lambda i: (i % n_samples, i))
        batches = [list(todo[i:i + size]) for i in range(0, len(todo), size)]
        prio = getattr(self.cluster, "priority", None)
        client.run(tasks.warm, prio)              # every worker loads the kernels once, up front
        rec = client.scatter(records, broadcast=True) if records else None
        spec_key = tasks.spec_key(spec)
        pending: dict = {}                         # future -> (cases, attempt)
        seq = iter(range(10**9))

        def submit(cases, attempt=0):
            key = f"study-{spec_key[:12]}-{cases[0]}-{len(cases)}-{attempt}-{next(seq)}"
            f = client.submit(tasks.run_batch, spec, cases, rec, prio, key=key, pure=False, retries=0)
            pending[f] = (cases, attempt)
            ac.add(f)

        ac = as_completed()
        queue = list(reversed(batches))
        limit = TASKS_PER_WORKER * n_workers
        while queue and len(pending) < limit:
            submit(queue.pop())
        for f in ac:
            cases, attempt = pending.pop(f)
            if f.status == "finished":
                results = f.result()
            else:
                exc = f.exception()
                reason = f"{type(exc).__name__}: {exc}"
                out.retried_tasks += 1
                if attempt == 0:                   # isolate: each case alone, once more
                    for c in cases:
                        submit([c], attempt=1)
                    results = []
                else:
                    results = [_failed((c, f"case failed twice on the cluster: {reason}")) for c in cases]
                    for r in results:
                        r.update({k: v for k, v in resolve_case(spec, r["index"]).to_dict().items()
                                  if k in ("group", "sample", "varied", "record", "duration", "params")})
            f.release()
            fresh = [r for r in results if r["index"] not in out.seen]
            if fresh:
                out.seen.update(r["index"] for r in fresh)
                out.done += len(fresh)
                out.failed += sum(r["status"] == "failed" for r in fresh)
                out.tripped += sum(r["status"] == "tripped" for r in fresh)
                if sink(fresh):
                    out.stopped = True
            if out.stopped or (stop is not None and stop()):
                out.stopped = True
                for g in list(pending):
                    g.cancel()
                pending.clear()
                break
            while queue and len(pending) < limit:
                submit(queue.pop())
        out.wall_s = self.clock() - t0
        return out
