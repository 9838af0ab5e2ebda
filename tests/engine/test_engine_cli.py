"""`qftlab engine --run spec.json`: one experiment locally, results on disk, bad input exit 2."""

from __future__ import annotations

import json
import signal
import subprocess
import sys

import numpy as np
import pytest
from support.procs import QFTLAB, ROOT, Proc, wait_for

from qftlab.cli import main
from rt_engine.core.channels import N_CHANNELS
from rt_engine.engine.executor import predict, prepare_run
from rt_engine.engine.spill_resume import SPILL
from rt_engine.rigs.virtual import VirtualRig


def _engine(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "qftlab", "engine", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout)


def test_local_run_writes_results(tmp_path):
    spec = {"record": "elcentro", "duration": 1.0, "mode": "realtime", "controller": "model-qft"}
    (tmp_path / "spec.json").write_text(json.dumps(spec))
    out = tmp_path / "out"
    r = _engine("--run", str(tmp_path / "spec.json"), "--out", str(out))
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout.strip().splitlines()[-1])
    assert summary["state"] == "completed" and summary["n_samples"] == 2001
    prep = prepare_run(spec, VirtualRig())
    np.testing.assert_array_equal(np.load(out / "signals.npy"), predict(prep.params, prep.ag))
    assert (out / "signals.csv").read_text().startswith("t [s],ag [m/s^2]")
    tel = json.loads((out / "telemetry.json").read_text())
    assert tel["paced"] is True and tel["lateness"]["n"] == 2000 and tel["mode"] == "realtime"
    assert json.loads((out / "indices.json").read_text())["J3"] == pytest.approx(summary["indices"]["J3"])
    res = json.loads((out / "result.json").read_text())
    assert res["final_state"]["t"] == pytest.approx(1.0) and res["reason"] is None


def test_local_run_that_trips_exits_1_with_the_reason(tmp_path):
    (tmp_path / "s.json").write_text(json.dumps({"record": "elcentro", "duration": 3.0,
                                                 "limits": {"stroke_m": 0.0005}}))
    r = _engine("--run", str(tmp_path / "s.json"), "--out", str(tmp_path / "o"), "--no-csv")
    assert r.returncode == 1
    summary = json.loads(r.stdout.strip().splitlines()[-1])
    assert summary["state"] == "aborted" and "stroke" in summary["reason"]
    assert not (tmp_path / "o" / "signals.csv").exists()


@pytest.mark.parametrize("spec,word", [
    ("{not json", "not valid JSON"), ('{"mode": "warp"}', "mode"), ('{"scale": -1}', "scale"),
    ('{"dt": 0.002}', "dt"), ('{"limits": {"force_n": 1e6}}', "limits.force_n"),
    ('{"rig": "net9"}', "rig"), ('{"record": "nowhere"}', "nowhere"), ('{"bogus": 1}', "bogus"),
    ('{"duration": -2}', "duration"), ('{"controller": "pid"}', "controller"),
])
def test_bad_spec_exits_2_with_one_line(tmp_path, capsys, spec, word):
    (tmp_path / "s.json").write_text(spec)
    assert main(["engine", "--run", str(tmp_path / "s.json"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and word in err, err
    assert not (tmp_path / "o").exists()


def test_bad_spec_in_a_real_process_exits_2(tmp_path):
    (tmp_path / "s.json").write_text('{"limits": {"force_n": 1e6}}')
    r = _engine("--run", str(tmp_path / "s.json"))
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "force_n" in r.stderr


def test_envelope_refusal_on_a_hardware_rig_exits_2(tmp_path):
    (tmp_path / "s.json").write_text(json.dumps({"record": "elcentro", "duration": 3.0, "rig": "net1",
                                                 "limits": {"force_n": 300}}))
    r = _engine("--run", str(tmp_path / "s.json"), "--rig", "net1=network:127.0.0.1:9")
    assert r.returncode == 2 and "envelope" in r.stderr and "force" in r.stderr, r.stderr


@pytest.mark.parametrize("sig,words", [(signal.SIGTERM, "engine stopped (SIGTERM)"),
                                       (signal.SIGINT, "engine interrupted (SIGINT)")], ids=["TERM", "INT"])
def test_a_signal_to_the_engine_e_stops_its_loop_process_and_keeps_the_samples(tmp_path, sig, words):
    """The paced loop runs in a child process; a signal to the engine reaches it as an e-stop
    through shared memory, and the engine still writes every sample up to the trip."""
    spec = {"record": "elcentro", "duration": 30.0, "mode": "realtime"}
    (tmp_path / "s.json").write_text(json.dumps(spec))
    out = tmp_path / "o"
    proc = Proc(QFTLAB + ["engine", "--run", str(tmp_path / "s.json"), "--out", str(out), "--no-csv"],
                stderr_apart=True)
    try:
        # into the run: its spill file holds rows (the signal handler is set before it is created);
        # a fixed sleep of 4 s was not past start-up on this box under load
        spill = out / SPILL

        def ended_or_under_way():
            return proc.poll() is not None or (spill.exists() and spill.stat().st_size > 8000 * N_CHANNELS)

        wait_for(ended_or_under_way, 120, "the run's spill file to hold 1000 rows")
        assert proc.poll() is None, (proc.text(), proc.err_text())
        proc.send_signal(sig)
        proc.wait(60)
    finally:
        proc.stop()
    assert proc.returncode == 1, proc.err_text()
    summary = json.loads(proc.text().strip().splitlines()[-1])
    assert summary["state"] == "aborted" and words in summary["reason"]
    n = summary["n_samples"]
    assert 1 < n < 60001   # stopped mid-run
    signals = np.load(out / "signals.npy")
    assert signals.shape[0] == n and np.isfinite(signals).all()
    prep = prepare_run(spec, VirtualRig())
    np.testing.assert_array_equal(signals, predict(prep.params, prep.ag)[:n])
    tel = json.loads((out / "telemetry.json").read_text())
    assert tel["isolation"] == "process" and tel["loop_process"] == "exit code 0"
    assert "sched_fifo" in tel["rt"]   # tried by default (80 where permitted, else the reason)
