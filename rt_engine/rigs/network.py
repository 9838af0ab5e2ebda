"""The network rig: the engine side of the UDP wire protocol (docs/rig-protocol.md).

Each loop step: the partitioned stepper computes the command (desired piston displacement,
voltage) from the building state, the command goes out, and the measurement with the same
``seq`` is awaited for at most ``reply_timeout`` (a fraction of Ts). Datagrams that are garbage,
fail the CRC, carry NaN, belong to another session, are replayed or arrive out of order are
counted and ignored. A step without a valid measurement holds the last one; ``timeout_steps``
consecutive such steps trip the run (reason ``timeout``). A rig that reports its safe state trips
the run too.

Sensor realism: by default (``realism=rig``) the rig's measurements are what its sensors give and
the spec's ``realism`` block is not applied (a real rig's noise, A/D and delay are its own). With
``realism=forward`` the engine sends the spec's realism in a protocol revision-1.1 ``Setup``
message before each arming command and refuses to start unless the rig confirms it
(``STATUS_SETUP``): that is how a test or demo makes ``qftlab rig-emulator`` reproduce a spec.
"""

from __future__ import annotations

import dataclasses
import math
import os
import select
import socket
import time

import numpy as np

from rt_engine.core.channels import CHANNEL_INDEX
from rt_engine.core.safety import Limits
from rt_engine.rigs import protocol as P
from rt_engine.rigs.base import Rig, RigError, RigSetup, RigTrip

__all__ = ["NetworkRig", "parse_hostport", "REALISM_MODES"]

REALISM_MODES = ("rig", "forward")

_IVC = CHANNEL_INDEX["v_cmd"]
_IXP = CHANNEL_INDEX["xp"]
COUNTER_KEYS = ("sent", "received", "valid", "garbage", "crc", "nan", "stale", "replayed", "out_of_order",
                "missed", "refused", "max_consecutive_missed")


def parse_hostport(arg: str | None, what: str = "network rig") -> tuple[str, int]:
    """``HOST:PORT`` -> (host, port); a `RigError` names what is wrong."""
    if not arg or ":" not in arg:
        raise RigError(f"{what}: expected HOST:PORT, got {arg!r}")
    host, _, port = arg.rpartition(":")
    try:
        p = int(port)
    except ValueError:
        raise RigError(f"{what}: port must be an integer, got {port!r}") from None
    if not (1 <= p <= 65535) or not host:
        raise RigError(f"{what}: bad address {arg!r} (port 1..65535)")
    return host, p


class NetworkRig(Rig):
    """UDP client of a rig controller (or ``qftlab rig-emulator``).

    Parameters
    ----------
    name : str
        Rig name advertised to the backend.
    host, port : str, int
        The rig controller's UDP address.
    limits : Limits, optional
        Hard limits of the rig.
    reply_fraction : float
        Fraction of Ts to wait for a step's measurement.
    arm_timeout_s : float
        How long `prepare` waits for the rig to answer the arming command.
    realism : str
        ``"rig"`` (default): the rig's own sensors; ``"forward"``: send the spec's realism in a
        Setup message and require the rig to apply it.
    spin_us : float
        After sending a step's command, busy-poll the socket this long for the measurement before
        blocking in ``select``: no wake-up latency for a reply that comes within it (measured here:
        round trip p50 110-150 us instead of 180 us). For a loop with a core of its own (a lab PC);
        0 (default) blocks at once: on a shared machine with the rig on it too (``qftlab serve``'s
        emulator) a SCHED_FIFO loop polling for 300 us starved the rig and tripped its runs.
    """

    kind = "network"
    hardware = True

    def __init__(self, name: str, host: str, port: int, limits: Limits | None = None,
                 reply_fraction: float = 0.8, arm_timeout_s: float = 1.0, realism: str = "rig",
                 spin_us: float = 0.0):
        super().__init__(name, limits)
        if realism not in REALISM_MODES:
            raise RigError(f"rig {name}: realism must be one of {', '.join(REALISM_MODES)}, got {realism!r}")
        self.realism = realism
        self.host, self.port = host, int(port)
        self.reply_fraction = float(reply_fraction)
        self.arm_timeout_s = float(arm_timeout_s)
        self.sock: socket.socket | None = None
        self.session = 0
        self.stepper = None
        self.c = dict.fromkeys(COUNTER_KEYS, 0)
        self.last_status = 0
        self._diag = np.zeros(4)
        self.spin_ns = int(float(spin_us) * 1000)
        self.spin_until_ns = 0

    @classmethod
    def from_arg(cls, name: str, arg: str | None) -> NetworkRig:
        """``HOST:PORT[+KEY=VALUE...]``; keys: ``timeout_steps`` (hard limit, default 10),
        ``reply_fraction`` (of Ts, default 0.8), ``arm_timeout_s`` (default 1), ``realism``
        (``rig``, default, or ``forward``), ``spin_us`` (busy-poll for the reply, default 0)."""
        addr, *opts = (arg or "").split("+")
        host, port = parse_hostport(addr, f"rig {name}")
        kw: dict = {}
        limits = Limits()
        for opt in opts:
            key, eq, val = opt.partition("=")
            try:
                if key == "timeout_steps" and eq:
                    limits = Limits(timeout_steps=int(val))
                elif key in ("reply_fraction", "arm_timeout_s", "spin_us") and eq:
                    kw[key] = float(val)
                elif key == "realism" and val in REALISM_MODES:
                    kw[key] = val
                else:
                    raise RigError(f"rig {name}: unknown option {opt!r} (timeout_steps=N, reply_fraction=F, "
                                   f"arm_timeout_s=S, spin_us=U, realism={'|'.join(REALISM_MODES)})")
            except ValueError as exc:
                raise RigError(f"rig {name}: bad option {opt!r}: {exc}") from None
        if not 0 < kw.get("reply_fraction", 0.8) <= 1:
            raise RigError(f"rig {name}: reply_fraction must be in (0, 1]")
        if not kw.get("arm_timeout_s", 1.0) > 0:
            raise RigError(f"rig {name}: arm_timeout_s must be > 0")
        if not 0 <= kw.get("spin_us", 0.0) <= 1e6:
            raise RigError(f"rig {name}: spin_us must be in [0, 1e6]")
        return cls(name, host, port, limits=limits, **kw)

    def describe(self) -> dict:
        d = super().describe()
        d["address"] = f"{self.host}:{self.port}"
        if self.realism != "rig":
            d["realism"] = self.realism
        return d

    # -- session ---------------------------------------------------------------------------
    def _open(self):
        if self.sock is not None:
            self.sock.close()
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.connect((self.host, self.port))
        except OSError as exc:
            s.close()
            raise RigError(f"rig {self.name}: cannot reach {self.host}:{self.port}: {exc}") from None
        s.setblocking(False)
        self.sock = s

    def _drain(self):
        while True:
            try:
                self.sock.recv(2048)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return

    def prepare(self, setup: RigSetup) -> None:
        from rt_engine.core.hybrid import PartitionedStepper

        self.dt = float(setup.params.dt)
        self.ts_ns = int(round(self.dt * 1e9))
        self.reply_ns = int(self.ts_ns * self.reply_fraction)
        self.timeout_steps = int(setup.limits.timeout_steps)
        self.limits_run = setup.limits
        warm = PartitionedStepper(setup.params, setup.ag[:3])   # load the compiled kernels now
        warm.command()
        warm.advance(0.0, 0.0, np.zeros_like(warm.initial_row), self._diag)
        self.stepper = PartitionedStepper(setup.params, setup.ag)
        self.c = dict.fromkeys(COUNTER_KEYS, 0)
        self.missed_run = 0
        self.seq = 0
        self.last_valid_seq = 0
        self.meas = None
        self._open()
        forward = self.realism == "forward"
        realism = setup.params.realism
        not_applied = 0
        # arming handshake: seq 0 with FLAG_ARM, t = Ts; retried until the rig answers. With
        # realism=forward each attempt is preceded by the Setup of the same session, and an answer
        # without STATUS_SETUP (the Setup was lost, or the rig does not take it) re-arms under a
        # new session: a rig may always be re-armed before the first step.
        deadline = time.monotonic() + self.arm_timeout_s
        self.session = 0
        while time.monotonic() < deadline:
            if self.session == 0:
                self.session = int.from_bytes(os.urandom(4), "little") or 1
                data = P.encode_command(self.session, 0, P.FLAG_ARM, self.dt, 0.0, 0.0)
                sdata = P.encode_realism_setup(self.session, realism) if forward else b""
            try:
                if sdata:
                    self.sock.send(sdata)
                self.sock.send(data)
            except OSError:
                pass
            m = self._await(0, time.monotonic_ns() + 50_000_000)
            if m is not None:
                if m.status & (P.STATUS_SAFE | P.STATUS_FAULT) or not m.status & P.STATUS_ARMED:
                    names = ", ".join(P.status_names(m.status))
                    raise RigError(f"rig {self.name}: refused to arm (status {names})")
                if forward and not m.status & P.STATUS_SETUP:
                    not_applied += 1
                    self.session = 0
                    continue
                self.meas = m
                return
        if not_applied:
            raise RigError(f"rig {self.name}: did not apply the forwarded realism setup ({not_applied} "
                           f"arming answers without STATUS_SETUP: a protocol revision-1.0 rig, or an "
                           f"emulator started with --no-setup)")
        raise RigError(f"rig {self.name}: no answer from {self.host}:{self.port} "
                       f"within {self.arm_timeout_s:g} s")

    def _await(self, seq: int, until_ns: int):
        """Wait until ``until_ns`` for the valid measurement of ``seq``; count everything else."""
        sock, c = self.sock, self.c
        while True:
            try:
                data = sock.recv(2048)
            except (BlockingIOError, InterruptedError):
                now = time.monotonic_ns()
                left = until_ns - now
                if left <= 0:
                    return None
                if now < self.spin_until_ns:   # busy-poll first: no wake-up latency
                    continue
                r, _, _ = select.select((sock,), (), (), left / 1e9)
                if not r:
                    return None
                continue
            except ConnectionRefusedError:
                c["refused"] += 1
                return None
            except OSError:
                c["refused"] += 1
                return None
            c["received"] += 1
            try:
                m = P.decode_measurement(data)
            except P.ProtocolError as exc:
                c["crc" if exc.kind == "crc" else "nan" if exc.kind == "nan" else "garbage"] += 1
                continue
            if m.session != self.session:
                c["stale"] += 1
            elif m.seq == seq:
                c["valid"] += 1
                return m
            elif m.seq <= self.last_valid_seq:
                c["replayed"] += 1
            else:
                c["out_of_order"] += 1

    def initial_row(self, row: np.ndarray) -> None:
        row[:] = self.stepper.initial_row

    def step(self, k: int, row: np.ndarray) -> None:
        xp_des, v_cmd = self.stepper.command()
        v = self.limits_run.clamp_voltage(v_cmd)
        self.seq = k
        t0 = time.monotonic_ns()
        try:
            self.sock.send(P.encode_command(self.session, k, 0, (k - 1) * self.dt, xp_des, v))
            self.c["sent"] += 1
        except OSError:
            self.c["refused"] += 1
        self.spin_until_ns = t0 + self.spin_ns
        m = self._await(k, t0 + self.reply_ns)
        if m is None:
            self.rtt_ns = -1
            self.c["missed"] += 1
            self.missed_run += 1
            if self.missed_run > self.c["max_consecutive_missed"]:
                self.c["max_consecutive_missed"] = self.missed_run
            m = self.meas
        else:
            self.rtt_ns = time.monotonic_ns() - t0
            self.missed_run = 0
            self.last_valid_seq = k
            self.meas = m
            self.last_status = m.status
        self._diag[0] = m.xp_cmd if math.isfinite(m.xp_cmd) else 0.0
        self._diag[1] = m.vp if math.isfinite(m.vp) else 0.0
        self._diag[2] = m.u_f if math.isfinite(m.u_f) else 0.0
        self._diag[3] = m.z if math.isfinite(m.z) else 0.0
        self.stepper.advance(m.xp, m.f, row, self._diag)
        row[_IVC] = v
        if self.missed_run >= self.timeout_steps:
            raise RigTrip("timeout", f"measurement timeout: {self.missed_run} consecutive steps without a "
                                     f"valid measurement from {self.host}:{self.port}", row_written=True)
        if m.status & P.STATUS_SAFE:
            raise RigTrip("rig", f"rig reports safe state ({', '.join(P.status_names(m.status))})",
                          row_written=True)

    def _send_flags(self, flags: int, count: int):
        xp = self.meas.xp if self.meas is not None else 0.0
        for _ in range(count):
            self.seq += 1
            try:
                self.sock.send(P.encode_command(self.session, self.seq, flags, self.seq * self.dt, xp, 0.0))
            except OSError:
                pass
            m = self._await(self.seq, time.monotonic_ns() + self.reply_ns)
            if m is not None:   # the rig took it: its status says so (hold, safe...)
                self.last_status = m.status
                if (flags & P.FLAG_HOLD and self.safe_ns is None
                        and m.status & (P.STATUS_HOLD | P.STATUS_SAFE)):
                    self.safe_ns = time.monotonic_ns()   # the rig says it holds: safe

    def resume_after_loop(self, last_row: np.ndarray, next_step: int) -> None:
        # the rig answers only higher sequence numbers; hold where the piston last was measured
        self.seq = max(self.seq, int(next_step))
        if self.meas is not None and math.isfinite(last_row[_IXP]):
            self.meas = dataclasses.replace(self.meas, xp=float(last_row[_IXP]))

    def safe_stop(self, estop: bool = False) -> None:
        self.safe_ns = None
        if self.sock is None:
            return
        self._send_flags(P.FLAG_HOLD | (P.FLAG_ESTOP if estop else 0), 3)

    def finish(self) -> None:
        if self.sock is None:
            return
        self._send_flags(P.FLAG_END, 1)
        self._drain()

    def counters(self) -> dict:
        return dict(self.c, last_status=P.status_names(self.last_status),
                    realism="forwarded" if self.realism == "forward" else "rig")

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None
