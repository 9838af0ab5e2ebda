"""An engine killed (-9) mid-run uploads, once restarted, the rows its spill file holds that the
backend never got -- with the real backend, the real engine, kill -9 and a restart.

To make sure the spill file holds many unsent rows when the engine dies, the backend is frozen
(SIGSTOP) for two seconds first: the engine keeps running and spilling, its uploads hang. Then
the engine is killed, the backend thawed; its heartbeat watchdog fails the run.
"""

from __future__ import annotations

import os
import shutil
import signal
import threading
import time
from pathlib import Path

import httpx
import numpy as np
import pytest
from support.procs import QFTLAB, Proc, free_port, wait_for

from rt_engine.core.channels import N_CHANNELS
from rt_engine.engine.spill_resume import (
    REFUSED,
    SIDECAR,
    SPILL,
    ResumeResult,
    find_sidecars,
    recover_ring,
    write_sidecar,
)

ADMIN_PW = "resume-admin-password"
ROW_BYTES = N_CHANNELS * 8
# The heartbeat timeout: long enough that a live engine on this loaded 2-core VM is not taken for
# dead before it is killed, short enough for the test.
HEARTBEAT_S = 6.0
FREEZE_S = 2.0     # how long the backend is frozen before the kill (the backlog in the spill file)


class Lab:
    """The backend (``qftlab serve --no-engine``) and engines of one test, as real processes."""

    def __init__(self, home: Path, heartbeat_s: float = HEARTBEAT_S):
        self.home = home
        self.heartbeat_s = heartbeat_s
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.env = {**os.environ, "QFTLAB_HOME": str(home), "FIRST_ADMIN_PASSWORD": ADMIN_PW,
                    "ENGINE_HEARTBEAT_TIMEOUT": str(heartbeat_s), "PYTHONUNBUFFERED": "1"}
        self.procs: list[Proc] = []
        self.http = httpx.Client(base_url=self.url + "/api/v1", timeout=30)
        self.work = home / "engine-work"

    def start_backend(self):
        self.backend = self.spawn(["serve", "--no-engine", "--port", str(self.port), "--home",
                                   str(self.home)])
        self.backend.wait_line("qftlab serving on", 90)
        r = self.http.post("/auth/token", data={"username": "admin", "password": ADMIN_PW})
        r.raise_for_status()
        self.admin = {"Authorization": f"Bearer {r.json()['access_token']}"}
        self.token = self.new_token("resume-engine")
        self.engine_headers = {"Authorization": f"Bearer {self.token}"}
        (self.home / "engine-token").write_text(self.token + "\n")

    def new_token(self, name: str) -> str:
        r = self.http.post("/engines/tokens", headers=self.admin, json={"name": name})
        r.raise_for_status()
        return r.json()["token"]

    def spawn(self, args) -> Proc:
        p = Proc(QFTLAB + args, env=self.env, cwd=self.home)
        self.procs.append(p)
        return p

    def start_engine(self) -> Proc:
        eng = self.spawn(["engine", "--backend", self.url, "--token-file", str(self.home / "engine-token"),
                          "--name", "resume-engine", "--rig", "virtual", "--work-dir", str(self.work)])
        line = eng.wait_line("engine registered as", 120)
        self.engine_id = int(line.split()[-1])
        return eng

    def queue(self, **spec) -> int:
        body = {"record": "elcentro", "controller": "clipped-qft", **spec}
        r = self.http.post("/experiments", headers=self.admin, json=body)
        assert r.status_code == 201, r.text
        return r.json()["run_ids"][0]

    def run(self, run_id: int) -> dict:
        r = self.http.get(f"/runs/{run_id}", headers=self.admin)
        r.raise_for_status()
        return r.json()

    def stored_rows(self, run_id: int) -> np.ndarray:
        """Every stored row, exactly (JSON floats round-trip)."""
        js = self.http.get(f"/runs/{run_id}/signals", headers=self.admin,
                           params={"max_points": 200000}).json()
        assert js["decimation"] == 1
        return np.array(js["data"], dtype=float).reshape(-1, N_CHANNELS)

    def post_samples(self, run_id: int, start: int, data: bytes, headers=None, **params):
        return self.http.post(f"/engine/runs/{run_id}/samples", params={"start": start, **params},
                              headers={**(headers or self.engine_headers),
                                       "Content-Type": "application/octet-stream"}, content=data)

    def stop(self):
        for p in reversed(self.procs):
            p.stop()
        self.http.close()


@pytest.fixture
def start_lab(tmp_path):
    """A starter: ``start_lab(heartbeat_s)`` -> a Lab with its backend up; stopped at teardown."""
    labs = []

    def _start(heartbeat_s: float = HEARTBEAT_S) -> Lab:
        labs.append(Lab(tmp_path, heartbeat_s))
        labs[-1].start_backend()
        return labs[-1]

    try:
        yield _start
    finally:
        for lab in labs:
            lab.stop()


@pytest.fixture
def lab(start_lab):
    return start_lab()


class KeepAlive:
    """Heartbeats for a run on behalf of its killed engine (its token and engine id, the run's
    own progress and step), every 0.5 s until stopped: the run stays `running` however long a
    restarted engine takes to come up on a loaded machine."""

    def __init__(self, lab: Lab, run_id: int):
        run = lab.run(run_id)
        self.body = {"engine_id": lab.engine_id, "run_id": run_id, "progress": run["progress"],
                     "step": run["step"]}
        self.http = httpx.Client(base_url=lab.url + "/api/v1", headers=lab.engine_headers, timeout=30)
        self.beats = 0
        self.done = threading.Event()
        self.thread = threading.Thread(target=self._beat, daemon=True)
        self.thread.start()

    def _beat(self):
        while not self.done.is_set():
            try:
                r = self.http.post("/engine/heartbeat", json=self.body)
                self.beats += r.status_code == 200
            except httpx.HTTPError:
                pass
            self.done.wait(0.5)

    def stop(self):
        self.done.set()
        self.thread.join(35)
        self.http.close()


def _spill_rows(path: Path) -> int:
    return path.stat().st_size // ROW_BYTES if path.exists() else 0


def _kill_with_a_backlog(lab: Lab, eng: Proc, run_id: int) -> tuple[np.ndarray, Path]:
    """Run until samples stream, freeze the backend FREEZE_S (the spill grows, nothing is stored),
    kill the engine (-9), keep a copy of its spill file, thaw the backend. Returns (spill rows, run dir)."""
    run_dir = lab.work / f"run-{run_id}"
    wait_for(lambda: lab.run(run_id)["stored_until"] > 1000, 90,
             lambda: f"the run to stream samples: {lab.run(run_id)}\n{eng.text()[-2000:]}")
    assert (run_dir / SIDECAR).exists() and (run_dir / SPILL).exists()
    os.kill(lab.backend.pid, signal.SIGSTOP)
    try:
        n0 = _spill_rows(run_dir / SPILL)
        time.sleep(FREEZE_S)
        assert _spill_rows(run_dir / SPILL) > n0 + 1000, "the engine did not keep spilling"
        os.kill(eng.pid, signal.SIGKILL)
        lab.t_kill = time.monotonic()   # (the copy below takes a while on a loaded machine)
        assert eng.wait(10) == -signal.SIGKILL
        time.sleep(0.3)   # the loop process dies with it
        # what is on disk: the spill file plus the rows the loop's ring file holds beyond it
        # (recovered on a copy: the restarted engine does that itself)
        copy = lab.home / f"copy-{run_id}"
        shutil.copytree(run_dir, copy)
        n_ring = recover_ring(copy)
        raw = (copy / SPILL).read_bytes()
    finally:
        os.kill(lab.backend.pid, signal.SIGCONT)
    assert raw and len(raw) % ROW_BYTES == 0
    spill = np.frombuffer(raw, dtype="<f8").reshape(-1, N_CHANNELS)
    print(f"\nkilled with {len(spill)} rows on disk, {n_ring} of them only in the ring file")
    return spill.copy(), run_dir


def _check_recovered(lab: Lab, run_id: int, spill: np.ndarray, stored_before: int, run_dir: Path):
    run = lab.run(run_id)
    assert run["state"] == "failed", run                          # never brought back
    assert run["stored_until"] == len(spill)
    stored = lab.stored_rows(run_id)
    assert stored.shape == spill.shape
    assert np.array_equal(stored, spill)                           # every row, bit for bit
    np.testing.assert_allclose(np.diff(stored[:, 0]), 5e-4, rtol=1e-9)   # contiguous from t = 0
    n_rec = len(spill) - stored_before
    assert run["reason"] == (f"engine heartbeat lost; {n_rec} samples recovered afterwards from the "
                             f"engine's spill file after its restart")
    assert run["telemetry"]["recovered_samples"] == n_rec and run["telemetry"]["recovered_after_restart"]
    audit = lab.http.get("/audit", headers=lab.admin, params={"action": "run.samples_recovered"}).json()
    mine = [a for a in audit["data"] if a["target"] == f"run:{run_id}"]
    assert sum(a["detail"]["n"] for a in mine) == n_rec and all(a["detail"]["after_restart"] for a in mine)
    assert not (run_dir / SIDECAR).exists() and not (run_dir / SPILL).exists()   # upload done
    return n_rec


def test_restarted_engine_uploads_the_rows_a_kill_9_left_on_its_spill_file(lab):
    eng = lab.start_engine()
    run_id = lab.queue(duration=30.0, mode="realtime")
    spill, run_dir = _kill_with_a_backlog(lab, eng, run_id)
    t_kill = lab.t_kill
    run = wait_for(lambda: (r := lab.run(run_id))["state"] != "running" and r, 60,
                   "the watchdog to fail the run")
    assert time.monotonic() - t_kill >= lab.heartbeat_s - 2.5
    assert run["state"] == "failed" and run["reason"] == "engine heartbeat lost"
    stored_before = run["stored_until"]
    assert stored_before <= len(spill) - 2000, (stored_before, len(spill))   # the backlog
    assert np.array_equal(lab.stored_rows(run_id), spill[:stored_before])
    assert (run_dir / SIDECAR).exists()

    eng2 = lab.start_engine()
    line = eng2.wait_line(f"spill resume: run {run_id}:", 60)
    assert f"{len(spill) - stored_before} samples recovered" in line, line
    n_rec = _check_recovered(lab, run_id, spill, stored_before, run_dir)
    assert n_rec >= 2000
    print(f"\nrun {run_id}: {len(spill)} rows spilled, {stored_before} stored before the restart, "
          f"{n_rec} recovered")

    # idempotent by start: a resent chunk changes nothing, counts nothing
    r = lab.post_samples(run_id, 0, spill[:40].tobytes(), engine_id=lab.engine_id, resume="true")
    assert r.status_code == 200 and r.json()["stored_until"] == len(spill) and r.json()["abort"] is True
    assert lab.run(run_id)["telemetry"]["recovered_samples"] == n_rec
    # never for a run another engine owns: another token's engine, or another engine id
    other_tok = lab.new_token("other-engine")
    oh = {"Authorization": f"Bearer {other_tok}"}
    other = lab.http.post("/engine/register", headers=oh,
                          json={"name": "other-engine", "rigs": [{"name": "virtual", "kind": "virtual"}]})
    other_id = other.json()["engine_id"]
    extra = np.zeros((5, N_CHANNELS)).tobytes()
    assert lab.post_samples(run_id, len(spill), extra, headers=oh).status_code == 403
    assert lab.post_samples(run_id, len(spill), extra, headers=oh, engine_id=other_id).status_code == 403
    r = lab.post_samples(run_id, len(spill), extra, engine_id=other_id)       # this token, not its engine
    assert r.status_code == 403 and f"engine {lab.engine_id}" in r.json()["detail"]
    assert lab.run(run_id)["stored_until"] == len(spill)

    # a run that ended any other way takes no late rows: a completed one refuses (409), its state stays
    done_id = lab.queue(duration=0.5, mode="fast")
    done = wait_for(lambda: (r := lab.run(done_id))["state"] not in ("queued", "running") and r, 90,
                    "the short run to complete")
    assert done["state"] == "completed" and done["stored_until"] == 1001
    r = lab.post_samples(done_id, 1001, extra, engine_id=lab.engine_id, resume="true")
    assert r.status_code == 409 and "heartbeat watchdog" in r.json()["detail"]
    assert lab.post_samples(done_id, 1001, extra).status_code == 409          # an old engine's upload too
    assert lab.run(done_id)["state"] == "completed" and lab.run(done_id)["stored_until"] == 1001
    assert not list(lab.work.glob("run-*/" + SIDECAR))                        # nothing left to resume
    eng2.stop()


def test_engine_restarted_before_the_watchdog_waits_then_uploads(start_lab):
    """Restarted before the watchdog fired, the run is still `running` on the backend: the resume
    does not write into it (409 "still running"), waits in the background, and uploads once the
    watchdog failed it.

    The premise -- the run still `running` when the restarted engine asks -- holds by construction:
    from the thaw until the restarted engine has printed its resume line the test heartbeats for
    the run (KeepAlive); the watchdog can fail it only after that. (Left to a race, a 6 s timeout
    lost it twice here: a restarted engine took 20 s from the thaw to its resume line at load 13-19.)
    The 10 s timeout leaves 8 s after the 2 s freeze for the backend to take the first heartbeat."""
    lab = start_lab(10.0)
    eng = lab.start_engine()
    run_id = lab.queue(duration=30.0, mode="realtime")
    spill, run_dir = _kill_with_a_backlog(lab, eng, run_id)
    keep = KeepAlive(lab, run_id)
    t_thaw = time.monotonic()
    try:
        eng2 = lab.start_engine()
        line = eng2.wait_line(f"spill resume: run {run_id}:", 120)
        t_resume = time.monotonic() - t_thaw
        assert "pending" in line and "still running" in line, line
        assert lab.run(run_id)["state"] == "running"
    finally:
        keep.stop()
    assert keep.beats >= 1
    t_released = time.monotonic()
    line = wait_for(lambda: next((ln for ln in eng2.lines if f"run {run_id}:" in ln and "recovered" in ln),
                                 None), lab.heartbeat_s + 60,
                    lambda: f"the background resume; output:\n{eng2.text()[-2000:]}")
    assert time.monotonic() - t_released >= lab.heartbeat_s - 2.5     # only once the watchdog failed it
    print(f"\nrestarted engine's resume line {t_resume:.1f} s after the thaw; {keep.beats} heartbeats "
          f"kept the run; uploaded {time.monotonic() - t_released:.1f} s after they stopped")
    run = lab.run(run_id)
    stored_before = len(spill) - run["telemetry"]["recovered_samples"]
    assert f"{len(spill) - stored_before} samples recovered" in line
    assert stored_before <= len(spill) - 2000
    _check_recovered(lab, run_id, spill, stored_before, run_dir)
    # the restarted engine serves new work as usual meanwhile and after
    next_id = lab.queue(duration=0.5, mode="fast")
    assert wait_for(lambda: lab.run(next_id)["state"] == "completed", 90, "the next run")


def test_sidecars_of_others_are_left_and_unusable_ones_set_aside(tmp_path):
    """The local rules, without a backend: another backend's or engine's sidecar is skipped and
    kept; a sidecar with another row layout is refused (renamed, spill kept for a person)."""
    from rt_engine.engine.spill_resume import resume_all

    class Client:     # refuses to be called: none of these may reach a backend
        base = "http://127.0.0.1:1/api/v1/engine"

        def call(self, *a, **k):
            raise AssertionError("no call expected")

    work = tmp_path / "w"
    write_sidecar(work / "run-3", 3, 7, "http://elsewhere:8000/api/v1/engine")
    write_sidecar(work / "run-4", 4, 8, Client.base)
    write_sidecar(work / "run-5", 5, 7, Client.base)
    p = work / "run-5" / SIDECAR
    p.write_text(p.read_text().replace(f'"n_channels": {N_CHANNELS}', '"n_channels": 3'))
    (work / "run-5" / SPILL).write_bytes(b"\0" * 24)
    (work / "run-x").mkdir()
    (work / "run-x" / SIDECAR).write_text("{not json")
    lines = []
    res = {r.run_id: r for r in resume_all(Client(), 7, work, lines.append)}
    assert res[3].state == "skipped" and "elsewhere" in res[3].detail
    assert res[4].state == "skipped" and "engine 8" in res[4].detail
    assert res[5].state == "refused" and "3 channels" in res[5].detail
    assert res[None].state == "refused"
    assert (work / "run-3" / SIDECAR).exists() and (work / "run-4" / SIDECAR).exists()
    assert not (work / "run-5" / SIDECAR).exists() and (work / "run-5" / REFUSED).exists()
    assert (work / "run-5" / SPILL).exists()
    assert [s.parent.name for s in find_sidecars(work)] == ["run-3", "run-4"]
    assert len(lines) == 4 and all(ln.startswith("spill resume: run ") for ln in lines)
    assert ResumeResult(1, "done", rows=10, stored_before=4, stored_after=10).sent == 6
    shutil.rmtree(work)
