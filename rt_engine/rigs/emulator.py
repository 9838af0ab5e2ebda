"""The rig emulator: the rig side of the wire protocol (docs/rig-protocol.md) over UDP, with the
same damper + actuator + compensator models as the virtual rig (``rt_engine.hybrid.Substructure``)
and its own command watchdog.

One session at a time. A command with ``FLAG_ARM`` opens a session (its ``t`` field carries the
loop step Ts) and resets the physics; each later command with a higher ``seq`` advances the
physics one step and is answered with a measurement echoing ``session`` and ``seq``. No valid
command within the watchdog timeout (counted from the first step command after arming) -> safe
state (voltage 0, piston held), latched for the session and reported in the status bits.
"""

from __future__ import annotations

import math
import select
import socket
import threading
import time
from collections.abc import Callable

from rt_engine.rigs import protocol as P

__all__ = ["RigEmulator", "default_physics"]


def default_physics(dt: float):
    """The emulator's physics for loop step ``dt``: a ``Substructure`` with default parameters."""
    from rt_engine.hybrid import Substructure
    from rt_engine.params import SimulationParams

    return Substructure(SimulationParams(dt=dt))


class RigEmulator:
    """A UDP rig emulator.

    Parameters
    ----------
    host, port : str, int
        Address to bind (port 0 picks a free one; see ``address`` after `bind`).
    watchdog_ms : float
        Command timeout that puts an armed session in its safe state.
    physics : callable
        ``physics(dt) -> obj`` with ``obj.step(xp_des, v_cmd) -> (xp_cmd, xp, vp, f_d, u_f, z)``.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 0, watchdog_ms: float = 10.0,
                 physics: Callable = default_physics):
        if not (0 <= int(port) <= 65535):
            raise ValueError(f"port: must be in 0..65535, got {port}")
        if not watchdog_ms > 0:
            raise ValueError(f"watchdog_ms: must be > 0, got {watchdog_ms}")
        self.host, self.port = host, int(port)
        self.watchdog_ns = int(watchdog_ms * 1e6)
        self.physics_factory = physics
        self.sock: socket.socket | None = None
        self.stop_event = threading.Event()
        self.counters = {"commands": 0, "bad": 0, "stale": 0, "sessions": 0, "watchdog_trips": 0,
                         "estops": 0}
        self._reset_session(None)

    def _reset_session(self, session: int | None):
        self.session = session
        self.armed = False
        self.last_seq = -1
        self.safe = 0          # status bits of a latched safe state (SAFE|WATCHDOG or SAFE|ESTOP)
        self.hold = False
        self.phys = None
        self.last_ns = 0
        self.meas = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)   # xp_cmd, xp, vp, f_d, u_f, z
        self.xp_hold = 0.0

    @property
    def address(self) -> tuple[str, int]:
        return self.sock.getsockname()[:2] if self.sock else (self.host, self.port)

    def warm_up(self, dt: float = 5e-4) -> None:
        """Build and step the physics once so the first session answers at once (JIT compile)."""
        phys = self.physics_factory(dt)
        phys.step(0.0, 0.0)

    def bind(self) -> tuple[str, int]:
        """Open and bind the socket; returns the bound address."""
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind((self.host, self.port))
        s.setblocking(False)
        self.sock = s
        return self.address

    def status(self) -> int:
        st = P.STATUS_ARMED if self.armed else 0
        if self.safe:
            st |= self.safe
        if self.hold:
            st |= P.STATUS_HOLD
        return st

    def _reply(self, addr, seq: int):
        xp_cmd, xp, vp, f_d, u_f, z = self.meas
        data = P.encode_measurement(self.session or 0, seq, self.status(), xp, f_d, xp_cmd, vp, u_f, z)
        try:
            self.sock.sendto(data, addr)
        except OSError:
            pass

    def _enter_safe(self, bits: int):
        if not self.safe:
            self.safe = P.STATUS_SAFE | bits
            self.xp_hold = self.meas[1]

    def handle(self, data: bytes, addr, now_ns: int) -> None:
        """Process one datagram (public for tests)."""
        try:
            cmd = P.decode_command(data)
        except P.ProtocolError:
            self.counters["bad"] += 1
            return
        if cmd.flags & P.FLAG_ARM:
            if cmd.session == self.session and cmd.seq <= self.last_seq:
                self.counters["stale"] += 1
                if cmd.seq == 0 and self.last_seq == 0:   # a retried arming: answer it again
                    self._reply(addr, 0)
                return
            dt = cmd.t
            if not (1e-5 <= dt <= 0.1):
                self._reset_session(cmd.session)
                self.safe = P.STATUS_SAFE | P.STATUS_FAULT
                self._reply(addr, cmd.seq)
                return
            self._reset_session(cmd.session)
            self.phys = self.physics_factory(dt)
            self.armed = True
            self.last_seq = cmd.seq
            self.last_ns = now_ns
            self.counters["sessions"] += 1
            self._reply(addr, cmd.seq)
            return
        if cmd.session != self.session or cmd.seq <= self.last_seq:
            self.counters["stale"] += 1
            return
        self.counters["commands"] += 1
        self.last_seq = cmd.seq
        self.last_ns = now_ns
        if cmd.flags & P.FLAG_ESTOP and not self.safe:
            self.counters["estops"] += 1
            self._enter_safe(P.STATUS_ESTOP)
        hold = bool(cmd.flags & (P.FLAG_HOLD | P.FLAG_END))
        if hold and not self.hold and not self.safe:
            self.xp_hold = self.meas[1]
        self.hold = hold
        if self.phys is not None:
            if self.safe or self.hold:
                self.meas = tuple(self.phys.step(self.xp_hold, 0.0))
            else:
                self.meas = tuple(self.phys.step(cmd.xp_des, min(max(cmd.v_cmd, 0.0), 5.0)))
            if not all(math.isfinite(v) for v in self.meas):
                self._enter_safe(P.STATUS_FAULT)
        self._reply(addr, cmd.seq)
        if cmd.flags & P.FLAG_END:
            self.armed = False

    def check_watchdog(self, now_ns: int) -> None:
        """Enter the safe state if an armed session has had no valid command within the timeout."""
        if (self.armed and self.last_seq > 0 and not self.safe and not self.hold
                and now_ns - self.last_ns > self.watchdog_ns):
            self.counters["watchdog_trips"] += 1
            self._enter_safe(P.STATUS_WATCHDOG)

    def serve_forever(self) -> None:
        """Serve until ``stop_event`` is set (checked at least every millisecond)."""
        if self.sock is None:
            self.bind()
        sock = self.sock
        while not self.stop_event.is_set():
            r, _, _ = select.select([sock], [], [], 0.001)
            if r:
                while True:
                    try:
                        data, addr = sock.recvfrom(2048)
                    except (BlockingIOError, InterruptedError):
                        break
                    except OSError:
                        break
                    self.handle(data, addr, time.monotonic_ns())
            self.check_watchdog(time.monotonic_ns())

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None
