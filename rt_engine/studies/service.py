"""The study runner as a service: claim studies from the backend, run their missing cases on
Dask, post the results, finish.

It talks to the backend over HTTP with an engine token, like an engine, rather than to the
database: the backend stays the only writer of the database, the runner can live on the Dask
cluster's host without database credentials, and case results reuse the engine API's
idempotency model (a result posted twice is stored once). Resuming is the claim's job: a study
whose runner died (or this runner, restarted) is handed out again with the indices already
stored, and only the others are submitted.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

from rt_engine.engine.backend_client import BackendClient, BackendError, BackendUnavailable
from rt_engine.studies.runner import BatchScheduler

__all__ = ["StudyService", "POST_CHUNK"]

POST_CHUNK = 500      # results per POST


class StudyService:
    """Claims and runs studies until ``stop`` is set.

    Parameters
    ----------
    client : BackendClient
    name : str
        Runner name (a restarted runner of the same name resumes its study at once).
    cluster : rt_engine.studies.cluster.Cluster
    poll_s, heartbeat_s : float
        Idle claim interval; heartbeat interval while a study runs.
    stop : threading.Event, optional
    log : callable, optional
        One line per event (claimed, finished, ...).
    """

    def __init__(self, client: BackendClient, name: str, cluster, poll_s: float = 1.0,
                 heartbeat_s: float = 2.0, stop: threading.Event | None = None,
                 log: Callable[[str], None] | None = None, batch_size: int | None = None):
        self.client, self.name, self.cluster = client, name, cluster
        self.poll_s, self.heartbeat_s = poll_s, heartbeat_s
        self.stop = stop or threading.Event()
        self.log = log or (lambda m: None)
        self.batch_size = batch_size

    def serve(self) -> None:
        """Claim and run studies until ``stop``."""
        while not self.stop.is_set():
            try:
                ans = self.client.call("POST", "/studies/claim", json={"runner": self.name})
            except BackendUnavailable as exc:
                self.log(f"claim: {exc}")
                ans = None
            if ans is None:
                self.stop.wait(self.poll_s)
                continue
            self.run_study(ans)

    def run_study(self, ans: dict) -> str:
        """Run the cases of a claim answer that are not stored yet; returns how it ended:
        ``completed``, ``stopped`` (cancelled / taken over / this runner stopping) or ``failed``."""
        sid, spec = ans["study_id"], ans["spec"]
        from rt_engine.core.study import parse_study

        n = parse_study(spec).n_cases
        done = set(ans.get("done") or [])
        todo = [i for i in range(n) if i not in done]
        self.log(f"study {sid}: claimed, {len(done)} of {n} cases stored, {len(todo)} to run")
        t0 = time.monotonic()
        state = {"done": 0, "stop": False, "pending": []}
        halt = threading.Event()

        def rate():
            dt = time.monotonic() - t0
            return state["done"] / dt if dt > 0 and state["done"] else None

        def post(results) -> bool:
            state["pending"].extend(results)
            while state["pending"]:
                chunk = state["pending"][:POST_CHUNK]
                try:
                    a = self.client.call("POST", f"/studies/{sid}/cases", retries=5,
                                         json={"runner": self.name, "results": chunk, "cases_per_s": rate()})
                except BackendUnavailable as exc:          # keep them; the next batch retries
                    self.log(f"study {sid}: results kept for later ({exc})")
                    return False
                del state["pending"][:len(chunk)]
                if a["stop"]:
                    self.log(f"study {sid}: told to stop ({a.get('reason')})")
                    state["stop"] = True
                    return True
            return False

        def sink(results) -> bool:
            state["done"] += len(results)
            return post(results)

        def beat():
            while not halt.wait(self.heartbeat_s):
                try:
                    a = self.client.call("POST", f"/studies/{sid}/heartbeat", retries=1,
                                         json={"runner": self.name, "cases_per_s": rate()})
                except (BackendUnavailable, BackendError):
                    continue
                if a.get("stop"):
                    state["stop"] = True

        hb = threading.Thread(target=beat, name=f"study-{sid}-heartbeat", daemon=True)
        hb.start()
        try:
            out = BatchScheduler(self.cluster, self.batch_size).run(
                spec, todo, sink, records=ans.get("records"),
                stop=lambda: state["stop"] or self.stop.is_set())
            while state["pending"] and not state["stop"] and not self.stop.is_set():
                if not post([]):
                    self.stop.wait(1.0)
        except Exception as exc:  # noqa: BLE001 - the cluster failed: the study is failed with the reason
            halt.set()
            self.log(f"study {sid}: failed: {type(exc).__name__}: {exc}")
            self._finish(sid, "failed", f"study runner: {type(exc).__name__}: {exc}"[:500])
            return "failed"
        finally:
            halt.set()
            hb.join(timeout=5)
        if out.stopped or state["stop"] or self.stop.is_set():
            return "stopped"
        self._finish(sid, "completed", None)
        self.log(f"study {sid}: completed {out.done} cases in {out.wall_s:.1f} s "
                 f"({out.failed} failed, {out.tripped} tripped)")
        return "completed"

    def _finish(self, sid: int, state: str, reason: str | None) -> None:
        try:
            self.client.call("POST", f"/studies/{sid}/finish", retries=5,
                             json={"runner": self.name, "state": state, "reason": reason})
        except (BackendUnavailable, BackendError) as exc:
            self.log(f"study {sid}: finish not recorded ({exc}); a later claim resumes it")
