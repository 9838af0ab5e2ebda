"""A paced run's loop in a process of its own: same samples as a thread, e-stop from the engine
within a step, a dying loop process ends the run failed with its samples and the rig made safe,
and the loop process never outlives the engine."""

from __future__ import annotations

import os
import signal
import sys
import textwrap
import threading
import time

import numpy as np
import pytest
from support.procs import Proc

from rt_engine.engine.executor import RtOptions, RunExecutor, RunState, prepare_run
from rt_engine.rigs.virtual import VirtualRig

SPEC = {"record": "elcentro", "duration": 1.0, "mode": "realtime"}


class SafeStopRecordingRig(VirtualRig):
    """The virtual rig, remembering (in the engine's memory) whether it was made safe."""

    def __init__(self):
        super().__init__("virtual")
        self.safe_stops = 0

    def safe_stop(self, estop: bool = False) -> None:
        self.safe_stops += 1
        super().safe_stop(estop)


def test_isolated_loop_gives_the_thread_loops_samples(tmp_path):
    rig = VirtualRig()
    prep = prepare_run(SPEC, rig)
    proc = RunExecutor(prep, rig, tmp_path / "p", write_csv=False).run()
    thread = RunExecutor(prep, rig, tmp_path / "t", rt=RtOptions(isolation="thread"), write_csv=False).run()
    assert proc.state is thread.state is RunState.COMPLETED
    assert proc.telemetry["isolation"] == "process" and thread.telemetry["isolation"] == "thread"
    assert proc.telemetry["loop_process"] == "exit code 0"
    np.testing.assert_array_equal(proc.signals, thread.signals)
    assert proc.indices == thread.indices
    # the telemetry came back from the loop process: one record per step, paced
    assert proc.telemetry["steps"] == prep.n_steps and proc.telemetry["lateness"]["n"] == prep.n_steps


def test_estop_from_an_engine_thread_stops_the_loop_process_within_a_step(tmp_path):
    rig = VirtualRig()
    prep = prepare_run(dict(SPEC, duration=4.0), rig)
    ex = RunExecutor(prep, rig, tmp_path, write_csv=False)
    seen = {}

    def press():
        while ex.head < 1000:
            time.sleep(0.0005)
        seen["head"] = ex.head
        ex.request_estop("operator pressed e-stop")

    th = threading.Thread(target=press)
    th.start()
    res = ex.run()
    th.join()
    assert res.state is RunState.ABORTED and res.trip.code == "estop"
    assert "operator pressed e-stop" in res.reason   # the engine's reason, not the loop's default
    # the request lands between two steps: at most one more step runs after the head we saw
    # (+1 for the head read racing a step; a stall of the VM can add steps, never remove them)
    assert seen["head"] - 1 <= res.trip.step <= seen["head"] + 1
    assert res.n_samples == res.trip.step + 1


def test_a_dying_loop_process_fails_the_run_keeps_its_samples_and_makes_the_rig_safe(tmp_path):
    rig = SafeStopRecordingRig()
    prep = prepare_run(SPEC, rig)

    def hook(k):   # runs in the loop process
        if k == 500:
            os.kill(os.getpid(), signal.SIGKILL)

    res = RunExecutor(prep, rig, tmp_path, step_hook=hook, write_csv=False).run()
    assert res.state is RunState.FAILED
    assert "loop process died (killed by signal 9" in res.reason
    assert res.fail_cause == res.finish_payload()["fail_cause"] == "loop_died"   # told to the backend
    assert res.n_samples == 501   # rows 0..500 were published before the kill
    assert np.isfinite(res.signals).all()
    assert rig.safe_stops == 1


def test_the_loop_process_dies_with_the_engine(tmp_path):
    pidfile = tmp_path / "loop.pid"
    script = textwrap.dedent(f"""
        import os
        from rt_engine.engine.executor import RunExecutor, prepare_run
        from rt_engine.rigs.virtual import VirtualRig
        rig = VirtualRig()
        prep = prepare_run({dict(SPEC, duration=30.0)!r}, rig)
        def hook(k):
            if k == 10:
                open({str(pidfile)!r}, "w").write(str(os.getpid()))
        RunExecutor(prep, rig, {str(tmp_path / "run")!r}, step_hook=hook, write_csv=False).run()
    """)
    engine = Proc([sys.executable, "-c", script])
    try:
        t_end = time.monotonic() + 60
        while not pidfile.exists() or not pidfile.read_text():
            assert engine.poll() is None, "the engine ended before its loop started"
            assert time.monotonic() < t_end, "the loop never started"
            time.sleep(0.05)
        loop_pid = int(pidfile.read_text())
        assert loop_pid != engine.pid
        os.kill(engine.pid, signal.SIGKILL)
        engine.wait(10)
        t_end = time.monotonic() + 5
        while _alive(loop_pid) and time.monotonic() < t_end:
            time.sleep(0.02)
        assert not _alive(loop_pid), "the loop process outlived its engine"
    finally:
        engine.stop()


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(") ")[-1][0] != "Z"   # a zombie has ended
    except FileNotFoundError:
        return False


def test_isolation_is_checked():
    with pytest.raises(ValueError, match="isolation"):
        RtOptions(isolation="fiber")


def test_a_dying_loop_process_leaves_a_network_rig_holding_not_waiting_for_its_watchdog(emulator, tmp_path):
    """The engine's copy of the network rig never saw the loop's sequence numbers; it must catch up
    so the rig takes its hold and end commands at once (the rig's watchdog is only the backstop)."""
    from rt_engine.core.safety import Limits
    from rt_engine.rigs import protocol as P
    from rt_engine.rigs.network import NetworkRig

    _, port = emulator(watchdog_ms=5000, rt_priority=50)   # a watchdog far too slow to be what holds it
    rig = NetworkRig("net1", "127.0.0.1", port, limits=Limits(timeout_steps=4000))
    prep = prepare_run(dict(SPEC, duration=3.0), rig)

    def hook(k):   # runs in the loop process
        if k == 500:
            os.kill(os.getpid(), signal.SIGKILL)

    res = RunExecutor(prep, rig, tmp_path, step_hook=hook, rt=RtOptions(fifo_priority=50),
                      write_csv=False).run()
    rig.close()
    assert res.state is RunState.FAILED and "loop process died" in res.reason
    assert res.n_samples == 501
    # the last answer the engine got is the rig's reply to its hold/end command: holding
    assert rig.last_status & P.STATUS_HOLD, P.status_names(rig.last_status)
    assert "hold" in res.telemetry["counters"]["last_status"]
