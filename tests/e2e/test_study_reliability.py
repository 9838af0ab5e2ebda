"""Studies with real processes: a real ``dask scheduler`` and ``dask worker`` processes, the
backend and ``qftlab study-runner``. A worker is SIGKILLed mid-study and so is the runner (then
restarted): every case ends stored exactly once, the study completes, and picked cases re-run
through the core's independent path (``simulate``: full signals, ``compute_indices``,
``envelope_peaks``) give the same indices."""

from __future__ import annotations

import csv
import io
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from e2e_procs import Service
from support.procs import Proc, free_port, stop_all, wait_for

pytestmark = pytest.mark.slow
DASK = str(Path(sys.executable).with_name("dask"))
EXACT = ("J1", "J3", "J4", "J5", "stroke_m", "force_n", "velocity_mps", "voltage_max", "drift_m",
         "tracking_peak_pct", "uncontrolled_peak_acc")
SUMS = ("J2", "J6", "tracking_rms_pct", "uncontrolled_rms_acc", "tracking_delay_ms")


class Dask:
    """A scheduler and named workers (``--no-nanny``: the process we kill is the worker)."""

    def __init__(self):
        self.port = free_port()
        self.address = f"tcp://127.0.0.1:{self.port}"
        self.scheduler = Proc([DASK, "scheduler", "--host", "127.0.0.1", "--port", str(self.port),
                               "--no-dashboard"])
        self.scheduler.wait_line("Scheduler at", 60)
        self.workers: dict[str, Proc] = {}

    def add_worker(self, name: str):
        w = Proc([DASK, "worker", self.address, "--nthreads", "1", "--no-nanny", "--name", name,
                  "--no-dashboard"])
        w.wait_line("Starting established connection", 90)
        self.workers[name] = w
        return w

    def stop(self):
        stop_all([*self.workers.values(), self.scheduler], timeout=20)


@pytest.fixture
def service(tmp_path):
    svc = Service(tmp_path)
    svc.start_backend()
    svc.login()
    yield svc
    svc.stop()


@pytest.fixture
def dask_cluster():
    d = Dask()
    yield d
    d.stop()


def _runner(svc: Service, token_file: Path, scheduler: str) -> Proc:
    p = svc._spawn(["study-runner", "--backend", svc.url, "--token-file", str(token_file),
                    "--name", "e2e-runner", "--scheduler", scheduler, "--batch", "4", "--poll-s", "0.2"])
    p.wait_line("qftlab study-runner e2e-runner", 180)
    return p


def _study(svc: Service, sid: int) -> dict:
    r = svc.http.get(f"/studies/{sid}", headers=svc.headers)
    r.raise_for_status()
    return r.json()


def test_kill_worker_and_runner_mid_study_every_case_stored_once(service, dask_cluster):
    svc = service
    dask_cluster.add_worker("w1")
    dask_cluster.add_worker("w2")
    tok = svc.http.post("/engines/tokens", headers=svc.headers, json={"name": "studies"}).json()["token"]
    token_file = svc.home / "study-token"
    token_file.write_text(tok + "\n")
    spec = {"name": "e2e", "base": {"record": "elcentro", "scale": 0.4, "duration": 20.0},
            "grid": [{"param": "controller", "values": ["passive-on", "clipped-qft", "model-qft"]}],
            "random": {"samples": 100, "seed": 11, "params": [
                {"param": "damper.alpha_a", "dist": "uniform", "pct": 20},
                {"param": "structure.k1", "dist": "uniform", "pct": 10}]}}
    r = svc.http.post("/studies", headers=svc.headers, json=spec, timeout=180)   # first use imports the core
    assert r.status_code == 201, r.text
    sid, n = r.json()["id"], r.json()["n_cases"]
    assert n == 300
    runner = _runner(svc, token_file, dask_cluster.address)
    wait_for(lambda: _study(svc, sid)["n_done"] >= 20, 240, lambda: f"first cases; {runner.text()[-2000:]}",
             interval=0.05)
    os.kill(dask_cluster.workers["w1"].pid, signal.SIGKILL)          # a worker dies mid-study
    dask_cluster.workers["w1"].wait(30)
    done_at_kill = _study(svc, sid)["n_done"]
    wait_for(lambda: _study(svc, sid)["n_done"] >= done_at_kill + 40, 240, "progress after the worker died",
             interval=0.05)
    s = _study(svc, sid)
    assert s["state"] == "running" and s["n_done"] < n, "the study finished before the runner could be killed"
    os.kill(runner.pid, signal.SIGKILL)                               # the runner dies mid-study
    runner.wait(30)
    stored_before = _study(svc, sid)["n_done"]
    dask_cluster.add_worker("w3")
    runner = _runner(svc, token_file, dask_cluster.address)         # restarted: resumes from the store
    try:
        final = wait_for(lambda: (s := _study(svc, sid))["state"] in ("completed", "failed") and s, 600,
                         lambda: f"the study to finish; {runner.text()[-2000:]}")
    finally:
        runner.stop(30)
    assert final["state"] == "completed", final
    assert final["n_done"] == n and final["claims"] == 2
    assert f"{stored_before} of {n} cases stored" in runner.text()   # the restart ran only the rest
    text = svc.http.get(f"/studies/{sid}/cases.csv", headers=svc.headers).text
    rows = list(csv.DictReader(io.StringIO(text)))
    assert sorted(int(r["index"]) for r in rows) == list(range(n))   # every case, exactly once
    assert svc.http.get(f"/studies/{sid}/cases", headers=svc.headers).json()["count"] == n
    _rerun_and_compare(svc, sid, final["spec"], [0, 101, 299])


def _rerun_and_compare(svc, sid, spec, picks):
    from rt_engine.core.indices import compute_indices
    from rt_engine.core.model.ground_motion import load_record
    from rt_engine.core.params import SimulationParams
    from rt_engine.core.safety import envelope_peaks
    from rt_engine.core.simulate import simulate
    from rt_engine.core.study import resolve_case

    for i in picks:
        stored = svc.http.get(f"/studies/{sid}/cases/{i}", headers=svc.headers).json()
        case = resolve_case(spec, i)
        assert stored["params"]["damper"] == case.params["damper"]
        p = SimulationParams.from_dict(case.params)
        res = simulate(load_record(case.record, p.scale), p, duration=case.duration)
        again = {**compute_indices(res.signals, res.reference, p), **envelope_peaks(res.signals)}
        for k in EXACT:
            assert stored["indices"][k] == again[k], (i, k)
        for k in SUMS:
            assert stored["indices"][k] == pytest.approx(again[k], rel=1e-12, abs=1e-15), (i, k)


def test_cli_study_on_an_existing_scheduler_and_bad_input(tmp_path, dask_cluster):
    dask_cluster.add_worker("w1")
    spec = {"base": {"record": "northridge", "duration": 5.0},
            "grid": [{"param": "scale", "values": [0.2, 0.4]}, {"param": "controller",
                                                               "values": ["passive-off", "model-qft"]}],
            "random": {"samples": 3, "seed": 2, "nominal": True,
                       "params": [{"param": "damper.c0a", "dist": "normal", "pct": 5}]},
            "thresholds": {"J3": 2.0}}
    path = tmp_path / "study.json"
    path.write_text(json.dumps(spec))
    out = subprocess.run([sys.executable, "-m", "qftlab", "study", str(path), "--scheduler",
                          dask_cluster.address, "--json", "--csv", str(tmp_path / "cases.csv")],
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    a = json.loads(out.stdout)
    assert a["cases"] == a["done"] == 16 and a["failed"] == 0 and a["cases_per_s"] > 0
    groups = a["summary"]["groups"]
    assert [g["values"] for g in groups][:2] == [{"scale": 0.2, "controller": "passive-off"},
                                                 {"scale": 0.2, "controller": "model-qft"}]
    assert all(g["n"] == 4 for g in groups) and "J3<2" in groups[0]["fractions"]
    rows = list(csv.DictReader((tmp_path / "cases.csv").open()))
    assert [int(r["index"]) for r in rows] == list(range(16))
    assert float(rows[0]["damper.c0a"]) == 754.41          # sample 0 is the nominal plant
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({**spec, "grid": [{"param": "scale", "values": [0.2, -1]}]}))
    out = subprocess.run([sys.executable, "-m", "qftlab", "study", str(bad), "--json"], capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 2 and out.stderr.count("\n") == 1 and "grid[0].values[1]" in out.stderr
