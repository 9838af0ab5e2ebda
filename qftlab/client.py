"""A small Python client of the qftlab REST API for automation: log in, submit, wait, fetch.

    from qftlab.client import Client
    with Client("http://127.0.0.1:8000", username="admin", password="...") as c:
        run_id = c.submit({"record": "elcentro", "controller": "clipped-qft"})[0]
        run = c.wait(run_id)
        print(c.indices(run_id))
        c.download_csv(run_id, "run.csv", channels=["t", "x1"])
"""

from __future__ import annotations

import time
from pathlib import Path

import httpx

__all__ = ["Client", "ApiError", "FINAL_STATES"]

FINAL_STATES = {"completed", "failed", "aborted", "cancelled"}


class ApiError(RuntimeError):
    """The API answered with an error: ``status`` and the server's readable ``detail``."""

    def __init__(self, status: int, detail: str, method: str, path: str):
        self.status, self.detail = status, detail
        super().__init__(f"{method} {path}: HTTP {status}: {detail}")


class Client:
    """Bearer-token client; give ``token`` or ``username`` + ``password``."""

    def __init__(self, base_url: str, token: str | None = None, *, username: str | None = None,
                 password: str | None = None, timeout: float = 30.0):
        self.http = httpx.Client(base_url=base_url.rstrip("/") + "/api/v1", timeout=timeout)
        if token is None:
            if not (username and password):
                raise ValueError("give token, or username and password")
            token = self.login(username, password)
        self.http.headers["Authorization"] = f"Bearer {token}"

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self.http.close()

    def _req(self, method: str, path: str, **kw) -> httpx.Response:
        r = self.http.request(method, path, **kw)
        if r.status_code >= 400:
            try:
                detail = r.json().get("detail", r.text)
            except ValueError:
                detail = r.text
            raise ApiError(r.status_code, str(detail), method, path)
        return r

    def login(self, username: str, password: str) -> str:
        r = self._req("POST", "/auth/token", data={"username": username, "password": password})
        return r.json()["access_token"]

    def submit(self, spec: dict) -> list[int]:
        """Queue an experiment (contracts.md §2, optionally with ``batch``); returns the run ids."""
        return self._req("POST", "/experiments", json=spec).json()["run_ids"]

    def check(self, spec: dict) -> dict:
        """The pre-run envelope check of a spec without queueing it (``POST /experiments/check``):
        ``{ok, queueable, rig, hardware, limits, peaks, violations, runs}``."""
        return self._req("POST", "/experiments/check", json=spec).json()

    def run(self, run_id: int) -> dict:
        return self._req("GET", f"/runs/{run_id}").json()

    def runs(self, **filters) -> list[dict]:
        return self._req("GET", "/runs", params=filters).json()["data"]

    def wait(self, run_id: int, timeout: float = 600.0, poll: float = 0.5) -> dict:
        """Poll until the run is final; returns it (TimeoutError after ``timeout`` s)."""
        t0 = time.monotonic()
        while True:
            run = self.run(run_id)
            if run["state"] in FINAL_STATES:
                return run
            if time.monotonic() - t0 > timeout:
                raise TimeoutError(f"run {run_id} still {run['state']} after {timeout:g} s")
            time.sleep(poll)

    def cancel(self, run_id: int) -> dict:
        return self._req("POST", f"/runs/{run_id}/cancel").json()

    def abort(self, run_id: int, reason: str = "e-stop") -> dict:
        return self._req("POST", f"/runs/{run_id}/abort", json={"reason": reason}).json()

    def approve(self, run_id: int) -> dict:
        """The second operator's approval of a queued run (the two-person rule)."""
        return self._req("POST", f"/runs/{run_id}/approve").json()

    def queue_state(self) -> dict:
        """``{"state": "armed"|"paused"|"held", "since", "by", "reason"}``."""
        return self._req("GET", "/queue").json()

    def estop(self, reason: str = "e-stop") -> dict:
        """EMERGENCY STOP: abort every running run and hold the queue (``aborted_runs`` in the answer)."""
        return self._req("POST", "/queue/estop", json={"reason": reason}).json()

    def pause(self, reason: str = "paused") -> dict:
        return self._req("POST", "/queue/pause", json={"reason": reason}).json()

    def arm(self, reason: str) -> dict:
        """Let queued runs start again; ``reason`` (why it is safe) is required."""
        return self._req("POST", "/queue/arm", json={"reason": reason}).json()

    def indices(self, run_id: int) -> dict:
        return self._req("GET", f"/runs/{run_id}/indices").json()["indices"]

    def download_csv(self, run_id: int, path: str | Path, channels: list[str] | None = None,
                     decimate: int = 1) -> Path:
        """Stream the run's signals to ``path`` (every sample unless ``decimate`` > 1)."""
        params = {"decimate": decimate}
        if channels:
            params["channels"] = ",".join(channels)
        path = Path(path)
        with self.http.stream("GET", f"/runs/{run_id}/signals.csv", params=params) as r:
            if r.status_code >= 400:
                r.read()
                raise ApiError(r.status_code, r.text, "GET", f"/runs/{run_id}/signals.csv")
            with path.open("wb") as f:
                for chunk in r.iter_bytes():
                    f.write(chunk)
        return path

    def indices_csv(self, run_ids: list[int]) -> str:
        return self._req("GET", "/runs/indices.csv", params={"ids": ",".join(map(str, run_ids))}).text

    # --- studies (docs/studies.md) ---------------------------------------------------------
    def submit_study(self, spec: dict) -> dict:
        """Queue a study (``POST /studies``); returns it (``id``, ``n_cases``, ``state``, ...)."""
        return self._req("POST", "/studies", json=spec).json()

    def study(self, study_id: int) -> dict:
        """A study with its progress, counters, throughput and ETA."""
        return self._req("GET", f"/studies/{study_id}").json()

    def studies(self, **filters) -> list[dict]:
        return self._req("GET", "/studies", params=filters).json()["data"]

    def wait_study(self, study_id: int, timeout: float = 3600.0, poll: float = 1.0) -> dict:
        """Poll until the study is completed, failed or cancelled; returns it."""
        t0 = time.monotonic()
        while True:
            s = self.study(study_id)
            if s["state"] in ("completed", "failed", "cancelled"):
                return s
            if time.monotonic() - t0 > timeout:
                raise TimeoutError(f"study {study_id} still {s['state']} after {timeout:g} s")
            time.sleep(poll)

    def cancel_study(self, study_id: int) -> dict:
        return self._req("POST", f"/studies/{study_id}/cancel").json()

    def study_cases(self, study_id: int, *, where: list[str] | None = None, **params) -> dict:
        """A page of cases: ``{"data": [...], "count": n}``; ``sort``, ``order``, ``status``,
        ``group``, ``skip``, ``limit``, and ``where=["J1>1", ...]`` filters."""
        q = dict(params)
        if where:
            q["where"] = list(where)
        return self._req("GET", f"/studies/{study_id}/cases", params=q).json()

    def study_case(self, study_id: int, index: int) -> dict:
        """One stored case with its full resolved parameters."""
        return self._req("GET", f"/studies/{study_id}/cases/{index}").json()

    def study_summary(self, study_id: int, thresholds: list[str] | None = None) -> dict:
        """Per group of grid values: statistics of each index and fractions (``thresholds=["J3<3"]``)."""
        return self._req("GET", f"/studies/{study_id}/summary", params={"threshold": thresholds or []}).json()

    def study_cases_csv(self, study_id: int, path: str | Path) -> Path:
        """Every stored case as CSV, written to ``path``."""
        path = Path(path)
        path.write_text(self._req("GET", f"/studies/{study_id}/cases.csv").text)
        return path

    def study_signals(self, study_id: int, cases: list[int] | None = None, worst: int = 5,
                      by: str = "J1") -> list[dict]:
        """Store the full signals of chosen cases of a finished study as runs (``cases`` by index,
        else the ``worst`` N by ``by``): ``[{"index", "run_id", "created", "max_rel_diff"}]``."""
        body = {"cases": list(cases)} if cases is not None else {"worst": worst, "by": by}
        return self._req("POST", f"/studies/{study_id}/signals", json=body).json()["runs"]

    def run_study_case(self, study_id: int, index: int, **options) -> dict:
        """Queue a case as an ordinary experiment (``rig``, ``mode``, ``priority``, ``nominal_plant``):
        ``{"experiment_id", "run_ids", "dropped"}``."""
        return self._req("POST", f"/studies/{study_id}/cases/{index}/run", json=options).json()

    def design_template(self, design_id: int) -> dict:
        """What a study over a saved design's template samples (``params``, ``n_vertices``, the law)."""
        return self._req("GET", f"/studies/templates/{design_id}").json()
