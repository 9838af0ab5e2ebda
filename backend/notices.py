"""Webhook deliveries, off the request and run paths (docs/notices.md).

Routes and the hub only *enqueue* an event (``run_ended``, ``estop``: a ``queue.put``, no I/O).
One daemon thread resolves each event to its webhooks (a short database session), signs the
JSON body with each webhook's secret (``X-Qftlab-Signature: sha256=<hex HMAC-SHA256 of the
body>``) and hands the POSTs to ``workers`` sender threads. A failed attempt (connection error,
timeout, a status other than 2xx) is retried after ``backoff``, 2x``backoff``, 4x... up to
``attempts`` tries; the outcome is written on the webhook's row (last status / error, counts).
"""

from __future__ import annotations

import hashlib
import heapq
import hmac
import itertools
import json
import queue
import threading
import time
import uuid
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from datetime import UTC, datetime

import httpx

from backend.crud.runs import get_indices
from backend.crud.webhooks import record_delivery, targets
from backend.models import Run, Webhook

__all__ = ["Notifier", "sign", "SIGNATURE_HEADER"]

SIGNATURE_HEADER = "X-Qftlab-Signature"


def sign(secret: str, body: bytes) -> str:
    return "sha256=" + hmac.new(secret.encode(), body, hashlib.sha256).hexdigest()


@dataclass(order=True)
class _Delivery:
    due: float
    seq: int
    hook_id: int = field(compare=False)
    url: str = field(compare=False)
    secret: str = field(compare=False)
    event: str = field(compare=False)
    delivery_id: str = field(compare=False)
    body: bytes = field(compare=False)
    attempt: int = field(default=1, compare=False)


def _iso(t) -> str | None:
    return None if t is None else t.replace(tzinfo=UTC).isoformat()


def run_payload(run: Run, indices: dict | None) -> dict:
    spec = run.spec or {}
    return {"id": run.id, "state": run.state, "reason": run.reason, "fail_cause": run.fail_cause,
            "trip_step": run.trip_step, "record": run.record, "scale": spec.get("scale"),
            "controller": run.controller, "rig": run.rig, "mode": run.mode, "hardware": run.hardware,
            "experiment_id": run.experiment_id, "experiment_name": run.experiment_name,
            "created_by": run.created_by, "progress": run.progress, "step": run.step, "n_steps": run.n_steps,
            "started_at": _iso(run.started_at), "finished_at": _iso(run.finished_at), "indices": indices,
            "href": f"/api/v1/runs/{run.id}"}


class Notifier:
    def __init__(self, sessionmaker, attempts: int = 5, backoff: float = 2.0, timeout: float = 5.0,
                 workers: int = 2, user_agent: str = "qftlab"):
        self.sessionmaker, self.attempts = sessionmaker, attempts
        self.backoff, self.timeout = backoff, timeout
        self.user_agent = user_agent
        self._q: queue.Queue = queue.Queue()
        self._seq = itertools.count()
        self.workers = workers
        self._thread: threading.Thread | None = None
        self._pool: ThreadPoolExecutor | None = None
        self._client: httpx.Client | None = None
        self.sent = 0           # attempts made (for tests and /health-like looks)

    # ---- producers (any thread; never block)
    def run_ended(self, run_id: int, status: dict | None = None) -> None:
        self._q.put(("end", run_id))

    def estop(self, run_id: int) -> None:
        self._q.put(("estop", run_id))

    def ping(self, hook_id: int) -> None:
        self._q.put(("ping", hook_id))

    # ---- lifecycle
    def start(self) -> None:
        if self._thread is None:
            self._pool = ThreadPoolExecutor(self.workers, thread_name_prefix="webhook")
            self._client = httpx.Client(timeout=self.timeout, follow_redirects=False)
            self._thread = threading.Thread(target=self._loop, name="notifier", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        if self._thread is not None:
            self._q.put(("stop", None))
            self._thread.join(timeout=5)
            self._thread = None
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._client.close()

    # ---- the thread
    def _loop(self) -> None:
        pending: list[_Delivery] = []
        while True:
            wait = None if not pending else max(0.0, pending[0].due - time.monotonic())
            try:
                kind, arg = self._q.get(timeout=wait)
            except queue.Empty:
                kind, arg = None, None
            if kind == "stop":
                return
            try:
                if kind == "retry":
                    heapq.heappush(pending, arg)
                elif kind is not None:
                    for d in self._resolve(kind, arg):
                        heapq.heappush(pending, d)
            except Exception as exc:  # noqa: BLE001 - a DB hiccup must not stop the notices
                print(f"notifier: {kind} {arg}: {type(exc).__name__}: {exc}", flush=True)
            now = time.monotonic()
            while pending and pending[0].due <= now:
                self._pool.submit(self._send, heapq.heappop(pending))

    def _resolve(self, kind: str, arg: int) -> list[_Delivery]:
        with self.sessionmaker() as s:
            if kind == "ping":
                hook = s.get(Webhook, arg)
                return [self._delivery(hook, "ping", {"webhook_id": hook.id})] if hook else []
            run = s.get(Run, arg)
            if run is None:
                return []
            payload = {"run": run_payload(run, get_indices(s, run.id))}
            if kind == "estop":
                return [self._delivery(h, "run.estop", payload) for h in targets(s, run, "estop")]
            out, seen = [], set()
            if run.trip_step is not None:       # a trip goes once to a webhook that asked for trips
                for h in targets(s, run, "trip"):
                    seen.add(h.id)
                    out.append(self._delivery(h, "run.trip", payload))
            out += [self._delivery(h, "run.finish", payload) for h in targets(s, run, "finish")
                    if h.id not in seen]
            return out

    def _delivery(self, hook: Webhook, event: str, payload: dict) -> _Delivery:
        did = uuid.uuid4().hex
        body = json.dumps({"event": event, "delivery": did, "webhook_id": hook.id,
                           "sent_at": datetime.now(UTC).isoformat(), **payload},
                          separators=(",", ":"), default=str).encode()
        return _Delivery(time.monotonic(), next(self._seq), hook.id, hook.url, hook.secret, event, did, body)

    def _send(self, d: _Delivery) -> None:
        status, error = None, None
        try:
            self.sent += 1
            r = self._client.post(d.url, content=d.body, headers={
                "Content-Type": "application/json", "User-Agent": self.user_agent,
                "X-Qftlab-Event": d.event, "X-Qftlab-Delivery": d.delivery_id,
                "X-Qftlab-Attempt": str(d.attempt), SIGNATURE_HEADER: sign(d.secret, d.body)})
            status = r.status_code
            if 200 <= status < 300:
                return self._record(d, status, None, True)
            error = f"HTTP {status}"
        except httpx.HTTPError as exc:
            error = f"{type(exc).__name__}: {exc}"
        if d.attempt < self.attempts:
            d.attempt += 1
            d.due = time.monotonic() + self.backoff * 2 ** (d.attempt - 2)
            d.seq = next(self._seq)
            self._q.put(("retry", d))
        else:
            self._record(d, status, f"{error} (after {d.attempt} attempts)", False)

    def _record(self, d: _Delivery, status, error, ok: bool) -> None:
        try:
            with self.sessionmaker() as s:
                record_delivery(s, d.hook_id, status, error, ok)
        except Exception as exc:  # noqa: BLE001
            print(f"notifier: recording delivery {d.delivery_id}: {exc}", flush=True)
