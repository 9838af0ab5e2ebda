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
