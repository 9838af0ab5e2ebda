"""The demo rig (``qftlab serve``'s emulator child and its network rig, docker-compose's services):
its measurement timeout is what a non-real-time host can hold and the run's telemetry says so; a
killed or stopped emulator still trips the run within that timeout; hardware rigs keep the strict
default. Real ``qftlab rig-emulator`` processes over loopback UDP."""

from __future__ import annotations

import os
import signal
import socket

import pytest
from engine_helpers import _env
from support.procs import QFTLAB, Proc, free_port

from qftlab.commands.rig_emulator import DEFAULT_RT_PRIORITY
from qftlab.commands.serve import DEMO_TIMEOUT_MS, demo_emulator_args, demo_rig_arg
from rt_engine.core.safety import Limits
from rt_engine.engine.executor import RunExecutor, RunState, prepare_run
from rt_engine.rigs.base import make_rig

SPEC = {"record": "elcentro", "duration": 4.0, "mode": "realtime", "rig": "emulator"}


def _fifo_permitted() -> bool:
    pid = os.fork()
    if pid == 0:   # probe in a child: this test process keeps its own scheduler
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
            os._exit(0)
        except OSError:
            os._exit(1)
    return os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1]) == 0


@pytest.fixture
def demo_emulator():
    """The demo's emulator exactly as serve starts it; yields (proc, port, ready line)."""
    port = free_port(socket.SOCK_DGRAM)
    proc = Proc(QFTLAB + demo_emulator_args(port), env=_env(), stderr_apart=True)
    try:
        line = proc.wait_line(f"listening on 127.0.0.1:{port}", 60)
        yield proc, port, line
    finally:
        proc.stop()   # SIGCONT first: a stopped process cannot handle SIGTERM


def test_the_demo_emulator_runs_real_time_where_permitted_with_the_demo_watchdog(demo_emulator):
    _, _, line = demo_emulator
    assert f"watchdog {DEMO_TIMEOUT_MS:g} ms" in line
    if _fifo_permitted():
        assert f"SCHED_FIFO {DEFAULT_RT_PRIORITY}" in line and "not permitted" not in line, line
    else:
        assert "not permitted" in line and "normal scheduler" in line, line


@pytest.mark.parametrize("how", [signal.SIGKILL, signal.SIGSTOP], ids=["killed", "stopped"])
def test_a_dead_or_stopped_demo_emulator_trips_the_run_within_the_demo_timeout(demo_emulator, tmp_path, how):
    proc, port, _ = demo_emulator
    rig = make_rig(demo_rig_arg(port))
    prep = prepare_run(SPEC, rig)
    timeout_steps = round(DEMO_TIMEOUT_MS / (prep.params.dt * 1e3))
    assert prep.limits.timeout_steps == timeout_steps
    kill_step = 1000

    def hook(k):   # in the loop process
        if k == kill_step:
            os.kill(proc.pid, how)

    ex = RunExecutor(prep, rig, tmp_path, step_hook=hook, write_csv=False)
    res = ex.run()
    rig.close()
    assert res.state is RunState.ABORTED and res.trip.code == "timeout", res.reason
    assert kill_step < res.trip.step <= kill_step + timeout_steps + 1
    # and in wall time: the steps in between are paced, plus however late the loop was
    late = ex.telemetry.late_ns
    wall_s = ((res.trip.step - kill_step) * prep.params.dt
              + (late[res.trip.step - 1] - late[kill_step - 1]) / 1e9)
    assert wall_s <= DEMO_TIMEOUT_MS / 1e3 + 0.1, wall_s
    tel = res.telemetry
    assert tel["measurement_timeout_ms"] == DEMO_TIMEOUT_MS
    assert tel["measurement_timeout_steps"] == timeout_steps


def test_hardware_rigs_keep_the_strict_default_timeout():
    rig = make_rig("lab=network:127.0.0.1:9100")
    assert rig.limits.timeout_steps == Limits().timeout_steps == 10
    prep = prepare_run(dict(SPEC, rig="lab", duration=0.1), rig)
    assert prep.limits.timeout_steps * prep.params.dt == pytest.approx(0.005)   # 5 ms, not the demo's
