"""The network rig against real processes over loopback UDP: the rig emulator (indices vs the
virtual rig, kill -9 -> timeout trip, watchdog) and a misbehaving rig (bad datagrams counted and
ignored, trip after the threshold, never a crash)."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from support.procs import ROOT, Proc

from rt_engine.core.indices import compute_indices
from rt_engine.core.safety import Limits
from rt_engine.engine.executor import RtOptions, RunExecutor, RunState, predict, prepare_run
from rt_engine.rigs import protocol as P
from rt_engine.rigs.network import NetworkRig

SPEC = {"record": "elcentro", "duration": 3.0, "mode": "realtime"}
# Stated tolerance of the hybrid (partitioned, over UDP) run against the coupled virtual rig: the
# force is held over each step instead of integrated with the structure, and on this shared VM a
# reply can miss its window (the step then holds the last measurement). Measured: < 1.5 %.
INDEX_RTOL = 0.05


@pytest.mark.parametrize("spin_us,emu_spin_us", [(300.0, 0.0), (0.0, 0.0), (300.0, 150.0)],
                         ids=["engine-polls", "both-block", "both-poll"])
def test_emulator_run_matches_the_virtual_rig_within_tolerance(emulator, tmp_path, spin_us, emu_spin_us):
    # SCHED_FIFO where permitted (as on a lab PC); the shared VM can still stall a process for
    # tens of ms, hence the long watchdog and timeout here (both are tested on their own below)
    _, port = emulator(watchdog_ms=2000, rt_priority=50, spin_us=emu_spin_us)
    rig = NetworkRig("net1", "127.0.0.1", port, limits=Limits(timeout_steps=4000), spin_us=spin_us)
    prep = prepare_run(SPEC, rig)
    res = RunExecutor(prep, rig, tmp_path, rt=RtOptions(fifo_priority=50), write_csv=False).run()
    rig.close()
    assert res.state is RunState.COMPLETED, res.reason
    assert res.n_samples == prep.n_steps + 1
    ref = compute_indices(predict(prep.params, prep.ag), prep.reference, prep.params)
    for key in ("J1", "J2", "J3", "J4", "J5", "J6"):
        assert res.indices[key] == pytest.approx(ref[key], rel=INDEX_RTOL), key
    c = res.telemetry["counters"]
    assert c["sent"] == prep.n_steps and c["valid"] > 0.5 * prep.n_steps
    assert c["garbage"] == c["crc"] == c["nan"] == c["stale"] == 0
    assert 0.5 * prep.n_steps < res.telemetry["rtt"]["n"] <= c["valid"]   # one RTT per answered step


def test_kill_9_of_the_emulator_trips_a_timeout_within_10_ms(emulator, tmp_path):
    proc, port = emulator(watchdog_ms=1000, rt_priority=50)
    timeout_steps = 20                         # 20 steps x 0.5 ms = 10 ms of simulated time
    rig = NetworkRig("net1", "127.0.0.1", port, limits=Limits(timeout_steps=timeout_steps))
    prep = prepare_run(SPEC, rig)
    # early in the run: on this shared VM a process can be stalled for > 10 ms now and then,
    # which (rightly) trips the run too; the shorter the exposure, the rarer that is
    kill_step = 300

    def hook(k):   # runs in the loop (its own process for this realtime run)
        if k == kill_step:
            os.kill(proc.pid, signal.SIGKILL)

    res = RunExecutor(prep, rig, tmp_path, step_hook=hook, rt=RtOptions(fifo_priority=50),
                      write_csv=False).run()
    rig.close()
    assert proc.wait(5) == -signal.SIGKILL, f"the run ended before the kill: {res.reason}"
    assert res.state is RunState.ABORTED and res.trip.code == "timeout", res.reason
    assert kill_step < res.trip.step <= kill_step + timeout_steps + 1
    assert (res.trip.step - kill_step) * prep.params.dt <= 0.0105
    assert res.n_samples == res.trip.step + 1
    assert np.isfinite(res.signals).all()
    assert res.signals[-1, 0] == pytest.approx(res.trip.step * prep.params.dt)


@pytest.fixture
def fake_rig():
    proc = Proc([sys.executable, str(Path(__file__).with_name("fake_rig.py"))])
    line = proc.wait_line("fake-rig listening", 60)
    yield int(line.rsplit(":", 1)[1])
    proc.stop()


def test_bad_datagrams_are_counted_ignored_and_the_silence_trips(fake_rig, tmp_path):
    rig = NetworkRig("bad", "127.0.0.1", fake_rig, limits=Limits(timeout_steps=40))
    # 20 ms: this shared VM stalls a process for a few ms every second or so (bench_engine's bare
    # loop), and a stall of the fake rig as long as the timeout would trip the run before step 100
    n_timeout = 40
    prep = prepare_run(dict(SPEC, duration=1.0, limits={"timeout_steps": n_timeout}), rig)
    res = RunExecutor(prep, rig, tmp_path, write_csv=False).run()
    rig.close()
    c = res.telemetry["counters"]
    assert res.state is RunState.ABORTED and res.trip.code == "timeout"
    # silent from step 100: the 40th consecutive step without a valid measurement trips
    assert 100 + n_timeout - 3 <= res.trip.step <= 100 + n_timeout - 1
    for key in ("garbage", "crc", "nan", "replayed", "out_of_order", "stale"):
        assert c[key] >= 1, (key, c)
    assert c["garbage"] >= n_timeout   # the noise after step 100 is garbage too
    assert c["missed"] >= n_timeout + 1     # the late step 60 and the silent tail
    assert res.n_samples == res.trip.step + 1 and np.isfinite(res.signals).all()


def _exchange(sock, data, expect=True):
    sock.send(data)
    if not expect:
        sock.settimeout(0.05)
        with pytest.raises(TimeoutError):
            sock.recv(2048)
        return None
    sock.settimeout(5)
    return P.decode_measurement(sock.recv(2048))


def test_emulator_watchdog_estop_and_bad_packets(emulator):
    proc, port = emulator(watchdog_ms=200)   # long enough that a loaded test box does not trip it early
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.connect(("127.0.0.1", port))
    m = _exchange(s, P.encode_command(11, 0, P.FLAG_ARM, 5e-4, 0.0, 0.0))
    assert (m.session, m.seq) == (11, 0) and m.status == P.STATUS_ARMED
    for k in range(1, 6):
        m = _exchange(s, P.encode_command(11, k, 0, (k - 1) * 5e-4, 1e-3, 5.0))
        assert m.seq == k and m.status == P.STATUS_ARMED
    assert m.u_f > 0 and m.xp != 0
    _exchange(s, b"garbage", expect=False)                                    # ignored, no answer
    _exchange(s, P.encode_command(11, 3, 0, 0.0, 0.0, 0.0), expect=False)   # replayed seq ignored
    time.sleep(0.6)                                                          # > watchdog
    xp_before = m.xp
    m = _exchange(s, P.encode_command(11, 6, 0, 0.0025, 5e-3, 5.0))
    assert m.status & P.STATUS_SAFE and m.status & P.STATUS_WATCHDOG
    assert m.xp == pytest.approx(xp_before, abs=2e-4)      # held, not following the 5 mm command
    # a new session clears it; an e-stop flag latches the safe state at once
    m = _exchange(s, P.encode_command(12, 0, P.FLAG_ARM, 5e-4, 0.0, 0.0))
    assert m.status == P.STATUS_ARMED
    m = _exchange(s, P.encode_command(12, 1, P.FLAG_ESTOP, 0.0, 1e-3, 5.0))
    assert m.status & P.STATUS_SAFE and m.status & P.STATUS_ESTOP
    s.close()
    assert proc.stop() == 0
    err = proc.err_text()
    assert "bad=1" in err and "watchdog_trips=1" in err and "estops=1" in err


def test_emulator_cli_bad_port_exits_2_with_one_line():
    r = subprocess.run([sys.executable, "-m", "qftlab", "rig-emulator", "--port", "70000"], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "port" in r.stderr


def test_estop_on_the_emulator_holds_the_rig_and_records_its_confirmation(emulator, tmp_path):
    """An e-stop during a realtime run on the emulator: the loop trips at the next step, the rig
    is sent HOLD+ESTOP and confirms it (its answer's status); the telemetry has when the loop saw
    the e-stop and when the rig confirmed the safe state (bound generous: a loaded shared VM)."""
    _, port = emulator(watchdog_ms=2000, rt_priority=50)
    rig = NetworkRig("net1", "127.0.0.1", port, limits=Limits(timeout_steps=4000))
    prep = prepare_run(dict(SPEC, duration=1.0), rig)
    ex = None

    def hook(k):
        if k == 300:
            ex.request_estop("e-stop by test", source="test")

    ex = RunExecutor(prep, rig, tmp_path, step_hook=hook, write_csv=False)
    res = ex.run()
    rig.close()
    assert res.state is RunState.ABORTED and res.trip.code == "estop" and res.trip.step == 300
    est = res.telemetry["estop"]
    assert est["seen_step"] == 301 and est["seen_mono_ns"] >= est["seen_deadline_mono_ns"]
    assert 0 <= est["seen_to_safe_steps"] < 20, est       # HOLD answered: well under a step, unloaded
    assert {"safe", "estop"} <= set(res.telemetry["counters"]["last_status"])
