"""The rig emulator: the rig side of the wire protocol (docs/rig-protocol.md) over UDP, with the
same damper + actuator + compensator models as the virtual rig (``rt_engine.core.hybrid.Substructure``)
and its own command watchdog.

One session at a time. A command with ``FLAG_ARM`` opens a session (its ``t`` field carries the
loop step Ts) and resets the physics; each later command with a higher ``seq`` advances the
physics one step and is answered with a measurement echoing ``session`` and ``seq``. No valid
command within the watchdog timeout (counted from the first step command after arming) -> safe
state (voltage 0, piston held), latched for the session and reported in the status bits.

Sensors: the rig's own realism settings (``realism``; the CLI's ``--lvdt-noise-m`` etc.: noise,
A/D, extra transport delay) apply to every session, unless the engine sent a revision-1.1
``Setup`` message for the session it then arms: that session uses the engine's settings and its
answers carry ``STATUS_SETUP`` (``accept_setup=False`` makes the emulator drop Setup messages, as
a real rig or a revision-1.0 rig does). Both go through the same model as the virtual rig
(``rt_engine.core.hybrid.Substructure``: the counter-based noise of step k depends on (seed, k) only,
the A/D grid is ``2 range / 2^bits``, the delay is a ring of whole steps).
"""

from __future__ import annotations

import dataclasses
import gc
import math
import select
import socket
import threading
import time
from collections.abc import Callable

from rt_engine.core.params import ParamsError, Realism
from rt_engine.rigs import protocol as P

__all__ = ["RigEmulator", "default_physics", "realism_from_setup"]


def default_physics(dt: float, realism: Realism | None = None):
    """The emulator's physics for loop step ``dt``: a ``Substructure`` with default parameters and
    the given sensor realism (the virtual rig's model, `rt_engine.core.hybrid`)."""
    from rt_engine.core.hybrid import Substructure
    from rt_engine.core.params import SimulationParams

    return Substructure(SimulationParams(dt=dt, realism=realism if realism is not None else Realism()))


def realism_from_setup(st: P.Setup) -> Realism:
    """The `Realism` a Setup message asks for (`ParamsError` names a bad field)."""
    return Realism(lvdt_noise_m=st.lvdt_noise_m, loadcell_noise_n=st.loadcell_noise_n,
                   adc_bits=st.adc_bits or None, extra_delay_steps=st.extra_delay_steps, seed=st.seed,
                   lvdt_range_m=st.lvdt_range_m, loadcell_range_n=st.loadcell_range_n)


class RigEmulator:
    """A UDP rig emulator.

    Parameters
    ----------
    host, port : str, int
        Address to bind (port 0 picks a free one; see ``address`` after `bind`).
    watchdog_ms : float
        Command timeout that puts an armed session in its safe state.
    realism : Realism, optional
        The rig's own sensor settings (noise, A/D, extra delay, seed) for every session that the
        engine does not set up itself.
    delay_s : float, optional
        Extra transport delay in seconds instead of ``realism.extra_delay_steps``: rounded to
        whole steps of each session's Ts.
    accept_setup : bool
        Apply the engine's Setup messages (protocol revision 1.1); False drops them.
    physics : callable
        ``physics(dt, realism) -> obj`` with ``obj.step(xp_des, v_cmd) -> (xp_cmd, xp, vp, f_d, u_f, z)``.
    spin_us : float
        While a session is armed, busy-poll the socket from ``spin_us`` before to ``spin_us`` after
        the next command is due (the last one's arrival + Ts), blocking in ``select`` otherwise:
        a command arriving in that window is answered without the wake-up latency of an idle CPU,
        and the emulator still sleeps part of every step (a CPU spinning all the time under
        SCHED_FIFO would be throttled by the kernel). 0 (default) always blocks.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 0, watchdog_ms: float = 10.0,
                 physics: Callable = default_physics, realism: Realism | None = None,
                 delay_s: float | None = None, accept_setup: bool = True, spin_us: float = 0.0):
        if not (0 <= int(port) <= 65535):
            raise ValueError(f"port: must be in 0..65535, got {port}")
        if not watchdog_ms > 0:
            raise ValueError(f"watchdog_ms: must be > 0, got {watchdog_ms}")
        if realism is not None and not isinstance(realism, Realism):
            raise ValueError(f"realism: must be a Realism, got {type(realism).__name__}")
        if delay_s is not None and not (math.isfinite(delay_s) and 0 <= delay_s <= 1.0):
            raise ValueError(f"delay_s: must be in [0, 1] s, got {delay_s}")
        self.host, self.port = host, int(port)
        self.watchdog_ns = int(watchdog_ms * 1e6)
        self.physics_factory = physics
        self.own_realism = realism if realism is not None else Realism()
        self.delay_s = delay_s
        self.accept_setup = bool(accept_setup)
        if not (math.isfinite(spin_us) and 0 <= spin_us <= 1e6):
            raise ValueError(f"spin_us: must be in [0, 1e6] us, got {spin_us}")
        self.spin_ns = int(spin_us * 1000)
        self.sock: socket.socket | None = None
        self.stop_event = threading.Event()
        self.counters = {"commands": 0, "bad": 0, "stale": 0, "sessions": 0, "watchdog_trips": 0,
                         "estops": 0, "setups": 0, "setups_applied": 0, "setups_dropped": 0, "faults": 0}
        self._pending: tuple[int, Realism | str] | None = None   # (session, realism or error) of a Setup
        self._reset_session(None)

    def _reset_session(self, session: int | None):
        self.session = session
        self.armed = False
        self.last_seq = -1
        self.safe = 0          # status bits of a latched safe state (SAFE|WATCHDOG or SAFE|ESTOP)
        self.hold = False
        self.phys = None
        self.last_ns = 0
        self.ts_ns = 0         # the session's loop step (from the arming command)
        self.meas = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)   # xp_cmd, xp, vp, f_d, u_f, z
        self.xp_hold = 0.0
        self.setup_applied = False   # this session runs with the engine's Setup
        self.realism: Realism | None = None   # what this session's sensors do

    def session_realism(self, dt: float) -> Realism:
        """The rig's own settings for a session at loop step ``dt`` (``delay_s`` -> whole steps)."""
        r = self.own_realism
        if self.delay_s is not None:
            r = dataclasses.replace(r, extra_delay_steps=int(round(self.delay_s / dt)))
        return r

    @property
    def address(self) -> tuple[str, int]:
        return self.sock.getsockname()[:2] if self.sock else (self.host, self.port)

    def warm_up(self, dt: float = 5e-4) -> None:
        """Build and step the physics once so the first session answers at once (JIT compile)."""
        phys = self.physics_factory(dt, self.session_realism(dt))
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
        if self.setup_applied:
            st |= P.STATUS_SETUP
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

    def _fault(self, session: int, addr, seq: int):
        self._reset_session(session)
        self.safe = P.STATUS_SAFE | P.STATUS_FAULT
        self.counters["faults"] += 1
        self._reply(addr, seq)

    def _setup(self, data: bytes) -> None:
        if not self.accept_setup:
            self.counters["setups_dropped"] += 1
            return
        try:
            st = P.decode_setup(data)
        except P.ProtocolError:
            self.counters["bad"] += 1
            return
        if st.session == self.session:   # a session's sensors cannot change once it is armed
            self.counters["stale"] += 1
            return
        self.counters["setups"] += 1
        try:
            self._pending = (st.session, realism_from_setup(st))
        except ParamsError as exc:
            self._pending = (st.session, str(exc))

    def handle(self, data: bytes, addr, now_ns: int) -> None:
        """Process one datagram (public for tests)."""
        if P.message_type(data) == P.TYPE_SETUP:
            self._setup(data)
            return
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
            pending, self._pending = self._pending, None
            setup = pending[1] if pending is not None and pending[0] == cmd.session else None
            if not (1e-5 <= dt <= 0.1) or isinstance(setup, str):   # bad Ts or a bad Setup
                self._fault(cmd.session, addr, cmd.seq)
                return
            realism = setup if setup is not None else self.session_realism(dt)
            try:
                phys = self.physics_factory(dt, realism)
            except ValueError:   # ParamsError, e.g. Ts above the model's RK4 limit, delay too long
                self._fault(cmd.session, addr, cmd.seq)
                return
            self._reset_session(cmd.session)
            self.phys = phys
            self.realism = realism
            self.setup_applied = setup is not None
            self.counters["setups_applied"] += int(self.setup_applied)
            self.armed = True
            self.ts_ns = int(dt * 1e9)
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
        # what was built so far (the physics, numba, the interpreter) is never scanned again: a
        # cyclic collection stays short whenever it comes (per-packet objects die by refcount)
        gc.collect()
        gc.freeze()
        sock, mono, spin = self.sock, time.monotonic_ns, self.spin_ns
        while not self.stop_event.is_set():
            now = mono()
            wait_ns = 1_000_000   # at most 1 ms between watchdog checks
            if spin and self.armed and self.ts_ns and self.last_ns:
                due = self.last_ns + self.ts_ns   # the next command, about
                if now < due - spin:
                    wait_ns = min(wait_ns, due - spin - now)
                elif now < due + spin:
                    wait_ns = 0   # in the window: poll without blocking
            if wait_ns:
                select.select([sock], [], [], wait_ns / 1e9)
            while True:
                try:
                    data, addr = sock.recvfrom(2048)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:
                    break
                self.handle(data, addr, mono())
            self.check_watchdog(mono())

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None
