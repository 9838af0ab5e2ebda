"""Browser tests: the real service (`qftlab serve`: backend, engine, rig emulator) as processes,
driven through Debian's Chromium with Playwright. Each session gets its own QFTLAB_HOME and free port."""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import pytest
from browser_helpers import ADMIN_PW
from support.procs import QFTLAB, Proc, free_port, stop_all, wait_for

CHROMIUM = "/usr/bin/chromium"
CHROME_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
               "--disable-component-update", "--disable-sync", "--no-first-run"]


@dataclass
class Lab:
    base: str
    procs: list = field(default_factory=list)
    token: str = ""

    @property
    def api(self) -> str:
        return self.base + "/api/v1"

    def client(self) -> httpx.Client:
        return httpx.Client(base_url=self.api, headers={"Authorization": f"Bearer {self.token}"}, timeout=30)

    def queue(self, **spec) -> int:
        body = {"record": "elcentro", "controller": "clipped-qft", "rig": "virtual", "mode": "fast", **spec}
        with self.client() as c:
            r = c.post("/experiments", json=body)
            assert r.status_code == 201, r.text
            return r.json()["run_ids"][0]

    def run(self, run_id: int) -> dict:
        with self.client() as c:
            r = c.get(f"/runs/{run_id}")
            assert r.status_code == 200, r.text
            return r.json()

    def wait_state(self, run_id: int, states, timeout: float = 120) -> dict:
        states = {states} if isinstance(states, str) else set(states)
        return wait_for(lambda: (r := self.run(run_id))["state"] in states and r, timeout,
                        f"run {run_id} to reach {states}", interval=0.3)


def _start(cmd, env, log) -> Proc:
    return Proc(cmd, env=env, log=log, new_session=True)


@pytest.fixture(scope="session")
def lab(tmp_path_factory):
    if not Path(CHROMIUM).exists():
        pytest.fail(f"{CHROMIUM} is missing: install Debian's chromium (.ci/run does)")
    home = tmp_path_factory.mktemp("qftlab-home")
    port = free_port()
    # ENGINE_HEARTBEAT_TIMEOUT: on the shared, heavily loaded box an engine busy with its first run
    # (kernel loading) missed the default 5 s and the run failed "engine heartbeat lost"
    env = {**os.environ, "QFTLAB_HOME": str(home), "FIRST_ADMIN_PASSWORD": ADMIN_PW, "SCRYPT_N": "16",
           "PYTHONUNBUFFERED": "1",
           "ENGINE_HEARTBEAT_TIMEOUT": os.environ.get("ENGINE_HEARTBEAT_TIMEOUT", "30")}
    lab = Lab(base=f"http://127.0.0.1:{port}")
    log = open(home / "processes.log", "w")  # noqa: SIM115 - closed at teardown
    try:
        # the whole service as `make run` starts it: backend, one engine, the rig emulator
        lab.procs.append(_start(QFTLAB + ["serve", "--host", "127.0.0.1", "--port", str(port)], env, log))
        wait_for(lambda: httpx.get(lab.api + "/health", timeout=2).status_code == 200, 180, "backend health")
        r = httpx.post(lab.api + "/auth/token", data={"username": "admin", "password": ADMIN_PW}, timeout=10)
        assert r.status_code == 200, r.text
        lab.token = r.json()["access_token"]

        def engine_online():
            with lab.client() as c:
                r = c.get("/engines")
                return r.status_code == 200 and any(e["state"] == "online" for e in r.json()["data"])

        wait_for(engine_online, 240, "an online engine")   # its kernels load first: > 60 s at load 20
        # warm-up: the engine's first run loads (or compiles) its numba kernels; do it before the tests
        warm = lab.queue(duration=0.5)
        lab.wait_state(warm, ("completed", "failed", "aborted"), 300)
        yield lab
    finally:
        stop_all(lab.procs, timeout=10)
        log.close()


@pytest.fixture(scope="session")
def browser():
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=CHROMIUM, args=CHROME_ARGS)
        yield b
        b.close()


# "Failed to load resource: ... status of 422" is how Chromium logs an HTTP error answer; a test
# that provokes one on purpose lists the status in page.allowed_status.
_RESOURCE = re.compile(r"Failed to load resource: the server responded with a status of (\d+)")


@pytest.fixture
def page(browser, lab):
    ctx = browser.new_context(viewport={"width": 1440, "height": 900}, accept_downloads=True)
    pg = ctx.new_page()
    pg.set_default_timeout(90_000)  # the shared box is often heavily loaded; waits are on conditions
    errors: list[str] = []
    pg.allowed_status = set()
    pg.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    pg.on("pageerror", lambda e: errors.append(f"page error: {e}"))
    yield pg
    ctx.close()
    bad = [e for e in errors if not ((m := _RESOURCE.search(e)) and int(m.group(1)) in pg.allowed_status)]
    assert not bad, f"console errors: {bad}"
