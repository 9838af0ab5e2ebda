"""The engine against a stand-in backend (a tiny HTTP server in the test): a backend down for
seconds mid-run loses no sample (ring -> spill file -> upload later), an abort answer trips the
run, and `qftlab engine --backend` registers, claims, runs, streams, finishes and stops on SIGTERM."""

from __future__ import annotations

import json
import threading
import time

import numpy as np
import pytest
from engine_helpers import backend_job, start_engine

from rt_engine.engine.backend_client import BackendClient, BackendError, BackendUnavailable
from rt_engine.engine.executor import RunExecutor, predict, prepare_run
from rt_engine.engine.worker import execute_job
from rt_engine.rigs.virtual import VirtualRig


def _expected(job):
    rig = VirtualRig()
    prep = prepare_run(job["spec"], rig)
    return predict(prep.params, prep.ag)


def test_backend_down_for_seconds_mid_run_loses_no_sample(fake_backend, tmp_path):
    fb = fake_backend
    job = backend_job(1, 4.0)
    client = BackendClient(fb.url, "tok", timeout_s=1.0)
    outage = {}

    def outage_thread():
        t_end = time.monotonic() + 60
        while fb.stored_until() < 1000 and time.monotonic() < t_end:   # the run is streaming
            time.sleep(0.01)
        fb.down()
        outage["down"] = time.monotonic()
        time.sleep(2.5)
        fb.up()
        outage["up"] = time.monotonic()

    th = threading.Thread(target=outage_thread)
    th.start()
    payload = execute_job(client, 7, job, {"virtual": VirtualRig()}, tmp_path).payload
    th.join()
    assert "down" in outage and "up" in outage
    assert payload["state"] == "completed", payload["reason"]
    assert payload["telemetry"]["upload_errors"] >= 1          # the outage was real
    rows = fb.rows()
    assert len(rows) == payload["n_samples"] == 8001
    np.testing.assert_array_equal(rows, _expected(job))        # every sample, bit for bit
    assert fb.finished[1]["n_samples"] == 8001 and fb.started[1]["n_steps"] == 8000
    assert not (tmp_path / "run-1" / "samples.f64").exists()   # spill removed once all is stored


def test_abort_answer_trips_the_run_and_keeps_every_sample(fake_backend, tmp_path):
    fb = fake_backend
    job = backend_job(2, 6.0)
    client = BackendClient(fb.url, "tok")

    def abort_later():
        t_end = time.monotonic() + 60
        while fb.stored_until() < 2000 and time.monotonic() < t_end:
            time.sleep(0.01)
        fb.abort_reason = "e-stop by user"

    threading.Thread(target=abort_later).start()
    payload = execute_job(client, 7, job, {"virtual": VirtualRig()}, tmp_path).payload
    assert payload["state"] == "aborted" and "e-stop by user" in payload["reason"]
    k = payload["trip_step"]
    assert 2000 < k < 12000 and payload["n_samples"] == k + 1
    np.testing.assert_array_equal(fb.rows(), _expected(job)[: k + 1])


def test_a_refused_spec_is_reported_failed_with_its_cause(fake_backend, tmp_path):
    """The backend learns why from ``fail_cause``, the person from the reason."""
    fb = fake_backend
    job = backend_job(4, 1.0)
    job["spec"]["rig"] = "shake-table"           # not a rig this engine drives
    res = execute_job(BackendClient(fb.url, "tok"), 7, job, {"virtual": VirtualRig()}, tmp_path)
    assert res.refused and res.delivered
    assert fb.finished[4]["state"] == "failed" and fb.finished[4]["fail_cause"] == "engine_refused"
    assert fb.finished[4]["reason"].startswith("refused: rig:")


def test_client_errors_are_named(fake_backend):
    bad = BackendClient(fake_backend.url, "wrong")
    with pytest.raises(BackendError, match="401"):
        bad.register("x", [])
    fake_backend.down()
    gone = BackendClient(fake_backend.url, "tok", retries=2, backoff_s=0.01)
    with pytest.raises(BackendUnavailable, match="register"):
        gone.register("x", [])
    fake_backend.up()
    with pytest.raises(ValueError, match="--backend"):
        BackendClient("ftp://x", "tok")


def test_engine_process_serves_the_backend_and_stops_on_sigterm(fake_backend, tmp_path):
    fb = fake_backend
    fb.jobs.append(backend_job(3, 1.5))
    token = tmp_path / "token"
    token.write_text("tok\n")
    proc = start_engine(["--backend", fb.url, "--token-file", str(token), "--rig", "virtual",
                         "--work-dir", str(tmp_path / "work"), "--poll-s", "0.1"])
    try:
        assert "engine registered as 7" in proc.wait_line("engine registered as", 60)
        line = proc.wait_line("run 3", 60)
        assert "completed" in line
        assert fb.finished[3]["state"] == "completed" and fb.finished[3]["n_samples"] == 3001
        np.testing.assert_array_equal(fb.rows(), _expected(backend_job(3, 1.5)))
        assert fb.started[3]["channels"][0] == "t"
        assert json.dumps(fb.finished[3]["telemetry"])   # JSON all the way
    finally:
        rc = proc.stop()
    assert rc == 0


def test_engine_backend_mode_bad_arguments_exit_2(tmp_path):
    url = "http://127.0.0.1:9"
    for args, word in ([["--backend", url], "--token-file"],
                       [["--backend", url, "--token-file", str(tmp_path / "none")], "--token-file"],
                       [["--backend", url, "--token-file", __file__, "--rig", "warp"], "warp"]):
        proc = start_engine(args)
        proc.wait(60)
        err = proc.err_text()
        assert proc.returncode == 2 and len(err.strip().splitlines()) == 1 and word in err, err


def test_engine_process_runs_a_job_on_the_emulator(fake_backend, emulator, tmp_path):
    """As `qftlab serve` wires it: --rig virtual,emulator=network:127.0.0.1:PORT."""
    fb = fake_backend
    _, port = emulator(watchdog_ms=1000)
    job = backend_job(4, 1.0)
    job["spec"]["rig"] = "emulator"
    fb.jobs.append(job)
    token = tmp_path / "token"
    token.write_text("tok")
    proc = start_engine(["--backend", fb.url, "--token-file", str(token), "--poll-s", "0.1",
                         "--rig", f"virtual,emulator=network:127.0.0.1:{port}+timeout_steps=400",
                         "--work-dir", str(tmp_path / "work")])
    try:
        proc.wait_line("engine registered as", 60)
        assert "completed" in proc.wait_line("run 4", 60)
    finally:
        assert proc.stop() == 0
    fin = fb.finished[4]
    assert fin["n_samples"] == 2001 and len(fb.rows()) == 2001
    assert fin["telemetry"]["rig_kind"] == "network" and fin["telemetry"]["counters"]["sent"] == 2000
    assert fb.started[4]["snapshot"]["rig"]["kind"] == "network"
    # indices computed over the rows the backend stored (their agreement with the virtual rig is
    # tested over a longer run in test_network_rig.py)
    assert fin["indices"]["J3"] == pytest.approx(100 * np.abs(fb.rows()[:, 2]).max())


class _StubUploader:
    """Refuses the first chunk (stored_until = start), then stores everything."""

    def __init__(self):
        self.store, self.refused = {}, 0

    def samples(self, start, data):
        if not self.refused:
            self.refused += 1
            return {"abort": False, "stored_until": start}
        self.store[start] = data
        return {"abort": False, "stored_until": start + len(data) // (8 * 21)}


def test_upload_follows_the_backends_stored_until(tmp_path):
    import os

    job = backend_job(5, 3.0)
    sig = _expected(job)
    prep = prepare_run(job["spec"], VirtualRig())
    stub = _StubUploader()
    ex = RunExecutor(prep, VirtualRig(), tmp_path, uploader=stub)
    path = tmp_path / "rows.f64"
    path.write_bytes(sig.astype("<f8").tobytes())
    fd = os.open(path, os.O_RDONLY)
    try:
        ex.tail = len(sig)
        assert ex.upload_pending(fd) is False and ex.uploaded == 0 and ex.upload_errors == 1
        assert ex.upload_pending(fd) is True and ex.uploaded == len(sig)
    finally:
        os.close(fd)
    assert sorted(stub.store) == list(range(0, len(sig), 4000))
    got = np.frombuffer(b"".join(stub.store[k] for k in sorted(stub.store)), "<f8").reshape(sig.shape)
    np.testing.assert_array_equal(got, sig)
