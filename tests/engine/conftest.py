from __future__ import annotations

import socket

import pytest
from engine_helpers import FakeBackend, start_emulator
from support.procs import free_port


@pytest.fixture
def emulator():
    """A `qftlab rig-emulator` subprocess; yields a starter -> (Proc, port)."""
    procs = []

    def _start(watchdog_ms: float = 10.0, rt_priority: int | None = None, spin_us: float = 0.0):
        port = free_port(socket.SOCK_DGRAM)
        proc = start_emulator(port, watchdog_ms, rt_priority, spin_us)
        procs.append(proc)
        return proc, port

    yield _start
    for p in procs:
        p.stop()


@pytest.fixture
def fake_backend():
    fb = FakeBackend()
    yield fb
    try:
        fb.close()
    except Exception:
        pass
