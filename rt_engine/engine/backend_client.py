"""HTTP client of the backend's engine API (docs/contracts.md section 3), with retry/backoff.

`BackendClient` makes the calls; `RunUploader` is what the run executor's sender thread uses for
one run: ``samples`` / ``heartbeat`` return ``None`` when the backend is away (the executor keeps
the rows in its spill file and retries later; uploads are idempotent by ``start``).
"""

from __future__ import annotations

import random
import time
import uuid

import httpx

__all__ = ["BackendClient", "BackendError", "BackendUnavailable", "RunUploader"]


class BackendError(ValueError):
    """The backend refused a call (4xx other than the retryable ones); names the call."""

    def __init__(self, call: str, status: int, detail: str):
        super().__init__(f"{call}: HTTP {status}: {detail}")
        self.call, self.status, self.detail = call, status, detail


class BackendUnavailable(ConnectionError):
    """The backend could not be reached (or answered 5xx) after the retries."""


class BackendClient:
    """Engine-token client of ``/api/v1/engine``.

    Parameters
    ----------
    base_url : str
        Backend root, e.g. ``http://127.0.0.1:8000`` (``/api/v1`` is added if missing).
    token : str
        The engine token (bearer).
    timeout_s : float
        Per-request timeout.
    retries : int
        Attempts per call for connection errors and 5xx/429 (exponential backoff with jitter).
    """

    def __init__(self, base_url: str, token: str, timeout_s: float = 5.0, retries: int = 3,
                 backoff_s: float = 0.05):
        url = base_url.rstrip("/")
        if not url.startswith(("http://", "https://")):
            raise ValueError(f"--backend: must be an http(s) URL, got {base_url!r}")
        if not url.endswith("/api/v1"):
            url += "/api/v1"
        self.base = url + "/engine"
        self.retries, self.backoff = max(1, int(retries)), float(backoff_s)
        self._claim_key: str | None = None
        self.token = token.strip()
        self.http = httpx.Client(timeout=timeout_s, headers={"Authorization": f"Bearer {self.token}"})

    def close(self):
        self.http.close()

    def commands_url(self, engine_id: int) -> str:
        """The WebSocket URL of this engine's command channel (same host, same token)."""
        return "ws" + self.base.removeprefix("http") + f"/commands?engine_id={int(engine_id)}"

    def call(self, method: str, path: str, *, json=None, content=None, params=None, retries=None,
             ok_statuses=(200,)):
        """One call with retries. Returns the decoded JSON (``None`` for 204).

        Raises
        ------
        BackendUnavailable
            Connection failures / 5xx / 429 on every attempt.
        BackendError
            Any other non-success answer.
        """
        n = self.retries if retries is None else max(1, retries)
        headers = {"Content-Type": "application/octet-stream"} if content is not None else None
        last = "no attempt"
        for attempt in range(n):
            try:
                r = self.http.request(method, self.base + path, json=json, content=content, params=params,
                                      headers=headers)
            except httpx.HTTPError as exc:
                last = f"{type(exc).__name__}: {exc}"
            else:
                if r.status_code == 204:
                    return None
                if r.status_code in ok_statuses or 200 <= r.status_code < 300:
                    return r.json() if r.content else {}
                if r.status_code >= 500 or r.status_code == 429:
                    last = f"HTTP {r.status_code}"
                else:
                    try:
                        detail = r.json().get("detail", r.text)
                    except ValueError:
                        detail = r.text
                    raise BackendError(f"{method} {path}", r.status_code, str(detail)[:300])
            if attempt + 1 < n:
                time.sleep(self.backoff * (2 ** attempt) * (0.5 + random.random()))
        raise BackendUnavailable(f"{method} {path}: backend unavailable ({last})")

    # -- the contract's calls ---------------------------------------------------------------
    def register(self, name: str, rigs: list[dict]) -> int:
        ans = self.call("POST", "/register", json={"name": name, "rigs": rigs})
        return int(ans["engine_id"])

    def claim(self, engine_id: int) -> dict | None:
        # one idempotency key per claim until an answer arrives: if a request times out after the
        # backend committed the claim, the retry (now or at the next poll) gets the same run back
        if self._claim_key is None:
            self._claim_key = uuid.uuid4().hex
        ans = self.call("POST", "/claim", json={"engine_id": engine_id, "claim_key": self._claim_key})
        self._claim_key = None
        return ans

    def heartbeat(self, engine_id: int, run_id: int | None, progress: float, step: int) -> dict:
        return self.call("POST", "/heartbeat", json={"engine_id": engine_id, "run_id": run_id,
                                                      "progress": progress, "step": step}, retries=1)

    def start(self, run_id: int, snapshot: dict, n_steps: int, channels: list[str]) -> dict:
        return self.call("POST", f"/runs/{run_id}/start",
                         json={"snapshot": snapshot, "n_steps": n_steps, "channels": channels})

    def samples(self, run_id: int, start: int, data: bytes) -> dict:
        return self.call("POST", f"/runs/{run_id}/samples", params={"start": start}, content=data, retries=1)

    def finish(self, run_id: int, payload: dict) -> dict | None:
        try:
            return self.call("POST", f"/runs/{run_id}/finish", json=payload)
        except BackendError as exc:
            if exc.status == 409:   # already final (e.g. failed by the heartbeat timeout)
                return {"already_final": True, "detail": exc.detail}
            raise


class RunUploader:
    """The executor's view of the backend for one run.

    ``samples``/``heartbeat`` return ``None`` when the backend is away and schedule the next try
    with exponential backoff (``backoff_s``). ``keep_trying`` is False once the run's rows have
    waited ``give_up_s`` after the loop ended without the backend coming back.
    """

    def __init__(self, client: BackendClient, engine_id: int, run_id: int, heartbeat_s: float = 1.0,
                 give_up_s: float = 600.0):
        self.client, self.engine_id, self.run_id = client, engine_id, run_id
        self.heartbeat_s = float(heartbeat_s)
        self.give_up_s = float(give_up_s)
        self.failures = 0
        self.first_failure: float | None = None
        self.last_error: str | None = None

    def _ok(self):
        self.failures = 0
        self.first_failure = None

    def _fail(self, exc: Exception):
        self.failures += 1
        self.last_error = str(exc)
        if self.first_failure is None:
            self.first_failure = time.monotonic()

    def backoff_s(self) -> float:
        return min(2.0, 0.05 * 2 ** min(self.failures, 6))

    def keep_trying(self) -> bool:
        return self.first_failure is None or time.monotonic() - self.first_failure < self.give_up_s

    def start(self, snapshot: dict, n_steps: int, channels: list[str], wait_s: float = 30.0) -> None:
        """Report the run started, retrying for up to ``wait_s`` (before the loop, so waiting is
        harmless). Raises `BackendUnavailable` after that, `BackendError` if refused."""
        t_end = time.monotonic() + wait_s
        delay = 0.1
        while True:
            try:
                self.client.start(self.run_id, snapshot, n_steps, channels)
                return
            except BackendUnavailable:
                if time.monotonic() + delay > t_end:
                    raise
                time.sleep(delay)
                delay = min(2.0, delay * 2)

    def samples(self, start: int, data: bytes) -> dict | None:
        try:
            ans = self.client.samples(self.run_id, start, data)
        except BackendError as exc:
            if exc.status in (404, 409, 410):   # the run is gone or final: stop uploading, stop the loop
                return {"abort": True, "reason": f"backend refused samples: {exc.detail}", "gone": True}
            self._fail(exc)
            return None
        except BackendUnavailable as exc:
            self._fail(exc)
            return None
        self._ok()
        return ans or {}

    def heartbeat(self, progress: float, step: int) -> dict | None:
        try:
            ans = self.client.heartbeat(self.engine_id, self.run_id, progress, step)
        except (BackendUnavailable, BackendError) as exc:
            self._fail(exc)
            return None
        return ans or {}
