"""The rig wire protocol: versioned, fixed-size, little-endian binary UDP messages with a session
id, sequence numbers and a CRC-32 trailer (documented for rig implementers in docs/rig-protocol.md).

Engine -> rig, once per loop step: ``Command`` (desired piston displacement, damper voltage, flags).
Rig -> engine, in reply: ``Measurement`` (echo of session and seq, status bits, measured piston
displacement, load-cell force, and the rig's diagnostics).

Revision 1.1 (same ``VERSION`` byte, backward compatible): an optional engine -> rig ``Setup``
message (type 3) sent before the arming command carries the run's sensor realism settings (noise,
A/D, extra delay) for rigs that emulate their sensors; a rig that applied it sets
``STATUS_SETUP`` in its answers of that session. A revision-1.0 rig drops type 3 (wrong type) and
never sets the bit, so the engine can tell.
"""

from __future__ import annotations

import math
import struct
import zlib
from dataclasses import dataclass

__all__ = [
    "VERSION", "REVISION", "MAGIC", "TYPE_COMMAND", "TYPE_MEASUREMENT", "TYPE_SETUP",
    "FLAG_ESTOP", "FLAG_HOLD", "FLAG_ARM", "FLAG_END",
    "STATUS_ARMED", "STATUS_SAFE", "STATUS_WATCHDOG", "STATUS_ESTOP", "STATUS_HOLD", "STATUS_FAULT",
    "STATUS_SETUP", "COMMAND_SIZE", "MEASUREMENT_SIZE", "SETUP_SIZE", "Command", "Measurement", "Setup",
    "ProtocolError", "encode_command", "decode_command", "encode_measurement", "decode_measurement",
    "encode_setup", "encode_realism_setup", "decode_setup", "message_type", "status_names",
]

MAGIC = b"QF"
VERSION = 1           # the header's version byte: changes only with an incompatible change
REVISION = "1.1"      # 1.1 = 1.0 + the optional Setup message and STATUS_SETUP (compatible)
TYPE_COMMAND = 1
TYPE_MEASUREMENT = 2
TYPE_SETUP = 3        # rev 1.1: engine -> rig, sensor realism for the next session (optional)

# Command flags (u32)
FLAG_ESTOP = 1 << 0   # emergency stop: rig goes to its safe state at once and latches it
FLAG_HOLD = 1 << 1    # hold: voltage 0, piston held where it is (sent after a trip)
FLAG_ARM = 1 << 2     # first command of a session: rig resets its state for a new run
FLAG_END = 1 << 3     # last command of a session: rig holds and disarms its watchdog

# Measurement status bits (u32)
STATUS_ARMED = 1 << 0     # a session is active and the rig follows commands
STATUS_SAFE = 1 << 1      # the rig is in its safe state (voltage 0, piston held)
STATUS_WATCHDOG = 1 << 2  # the safe state was entered because the command watchdog expired
STATUS_ESTOP = 1 << 3     # the safe state was entered because of an e-stop (command flag or local)
STATUS_HOLD = 1 << 4      # the rig is holding because the engine asked (FLAG_HOLD / FLAG_END)
STATUS_FAULT = 1 << 5     # rig-side fault (its own limit, sensor failure, ...)
STATUS_SETUP = 1 << 6     # rev 1.1: this session runs with the engine's Setup (realism) message

_STATUS_NAMES = {
    STATUS_ARMED: "armed", STATUS_SAFE: "safe", STATUS_WATCHDOG: "watchdog",
    STATUS_ESTOP: "estop", STATUS_HOLD: "hold", STATUS_FAULT: "fault", STATUS_SETUP: "setup",
}

# header: magic(2s) version(B) type(B) session(I) seq(I) flags|status(I)
_HEADER = "<2sBBIII"
_CMD = struct.Struct(_HEADER + "ddd")          # t, xp_des, v_cmd            (+ crc)
_MEAS = struct.Struct(_HEADER + "dddddd")      # xp, f, xp_cmd, vp, u_f, z   (+ crc)
# lvdt_noise_m, loadcell_noise_n, lvdt_range_m, loadcell_range_n, seed, adc_bits, extra_delay_steps
_SETUP = struct.Struct(_HEADER + "ddddQII")
_CRC = struct.Struct("<I")
COMMAND_SIZE = _CMD.size + 4        # 44 bytes
MEASUREMENT_SIZE = _MEAS.size + 4   # 68 bytes
SETUP_SIZE = _SETUP.size + 4        # 68 bytes


class ProtocolError(ValueError):
    """A datagram that is not a valid message; ``kind`` says why (size, magic, version, type, crc,
    nan)."""

    def __init__(self, kind: str, message: str):
        super().__init__(message)
        self.kind = kind


@dataclass(frozen=True, slots=True)
class Command:
    """One engine -> rig message."""

    session: int
    seq: int
    flags: int
    t: float       # s, simulated time of this step
    xp_des: float  # m, desired piston displacement
    v_cmd: float   # V, commanded damper voltage (already clamped to the rig's range)


@dataclass(frozen=True, slots=True)
class Measurement:
    """One rig -> engine message. ``xp`` and ``f`` are required; the diagnostics ``xp_cmd``, ``vp``,
    ``u_f``, ``z`` may be NaN when the rig does not know them."""

    session: int
    seq: int
    status: int
    xp: float      # m, measured piston displacement (LVDT)
    f: float       # N, measured damper force (load cell)
    xp_cmd: float = math.nan  # m, displacement command sent to the actuator (compensator output)
    vp: float = math.nan      # m/s, piston velocity
    u_f: float = math.nan     # V, filtered damper voltage
    z: float = math.nan       # 1, Bouc-Wen z (emulator only)


@dataclass(frozen=True, slots=True)
class Setup:
    """Engine -> rig (revision 1.1, optional): the sensor realism of the session ``session`` that
    the next arming command opens. Field meanings as in ``rt_engine.core.params.Realism``;
    ``adc_bits = 0`` means an ideal A/D (no quantisation)."""

    session: int
    lvdt_noise_m: float       # m, std of white noise on the LVDT
    loadcell_noise_n: float   # N, std of white noise on the load cell
    lvdt_range_m: float       # m, +- full scale of the LVDT A/D channel
    loadcell_range_n: float   # N, +- full scale of the load-cell A/D channel
    seed: int                 # seed of the counter-based noise (noise of step k = f(seed, k))
    adc_bits: int             # A/D resolution over +- range (0 = ideal)
    extra_delay_steps: int    # extra transport delay of the commands, loop steps


def _seal(body: bytes) -> bytes:
    return body + _CRC.pack(zlib.crc32(body) & 0xFFFFFFFF)


def _check(data: bytes, size: int, mtype: int) -> None:
    if len(data) != size:
        raise ProtocolError("size", f"datagram of {len(data)} bytes, expected {size}")
    if data[:2] != MAGIC:
        raise ProtocolError("magic", f"bad magic {data[:2]!r}, expected {MAGIC!r}")
    if data[2] != VERSION:
        raise ProtocolError("version", f"protocol version {data[2]}, expected {VERSION}")
    if data[3] != mtype:
        raise ProtocolError("type", f"message type {data[3]}, expected {mtype}")
    (crc,) = _CRC.unpack_from(data, size - 4)
    if zlib.crc32(data[: size - 4]) & 0xFFFFFFFF != crc:
        raise ProtocolError("crc", "CRC-32 mismatch")


def encode_command(session: int, seq: int, flags: int, t: float, xp_des: float, v_cmd: float) -> bytes:
    """Pack a command datagram (44 bytes)."""
    return _seal(_CMD.pack(MAGIC, VERSION, TYPE_COMMAND, session, seq, flags, t, xp_des, v_cmd))


def decode_command(data: bytes) -> Command:
    """Unpack and validate a command datagram.

    Raises
    ------
    ProtocolError
        Wrong size, magic, version, type, CRC, or a non-finite value.
    """
    _check(data, COMMAND_SIZE, TYPE_COMMAND)
    _, _, _, session, seq, flags, t, xp_des, v_cmd = _CMD.unpack_from(data)
    if not (math.isfinite(t) and math.isfinite(xp_des) and math.isfinite(v_cmd)):
        raise ProtocolError("nan", "non-finite value in command")
    return Command(session, seq, flags, t, xp_des, v_cmd)


def encode_measurement(session: int, seq: int, status: int, xp: float, f: float, xp_cmd: float = math.nan,
                       vp: float = math.nan, u_f: float = math.nan, z: float = math.nan) -> bytes:
    """Pack a measurement datagram (68 bytes)."""
    return _seal(_MEAS.pack(MAGIC, VERSION, TYPE_MEASUREMENT, session, seq, status, xp, f, xp_cmd, vp, u_f,
                            z))


def decode_measurement(data: bytes) -> Measurement:
    """Unpack and validate a measurement datagram.

    Raises
    ------
    ProtocolError
        Wrong size, magic, version, type, CRC, or a non-finite ``xp`` / ``f``.
    """
    _check(data, MEASUREMENT_SIZE, TYPE_MEASUREMENT)
    _, _, _, session, seq, status, xp, f, xp_cmd, vp, u_f, z = _MEAS.unpack_from(data)
    if not (math.isfinite(xp) and math.isfinite(f)):
        raise ProtocolError("nan", "non-finite measured displacement or force")
    return Measurement(session, seq, status, xp, f, xp_cmd, vp, u_f, z)


def encode_setup(session: int, lvdt_noise_m: float = 0.0, loadcell_noise_n: float = 0.0,
                 lvdt_range_m: float = 0.0127, loadcell_range_n: float = 3000.0, seed: int = 0,
                 adc_bits: int = 0, extra_delay_steps: int = 0) -> bytes:
    """Pack a setup datagram (68 bytes; header ``seq = 0``, ``flags = 0``)."""
    return _seal(_SETUP.pack(MAGIC, VERSION, TYPE_SETUP, session, 0, 0, lvdt_noise_m, loadcell_noise_n,
                             lvdt_range_m, loadcell_range_n, seed, adc_bits, extra_delay_steps))


def encode_realism_setup(session: int, realism) -> bytes:
    """The Setup datagram forwarding a ``rt_engine.core.params.Realism`` (or any object with its fields)."""
    r = realism
    return encode_setup(session, r.lvdt_noise_m, r.loadcell_noise_n, r.lvdt_range_m, r.loadcell_range_n,
                        r.seed, r.adc_bits or 0, r.extra_delay_steps)


def decode_setup(data: bytes) -> Setup:
    """Unpack and validate the format of a setup datagram (the values are the rig's to check).

    Raises
    ------
    ProtocolError
        Wrong size, magic, version, type, CRC, or a non-finite value.
    """
    _check(data, SETUP_SIZE, TYPE_SETUP)
    _, _, _, session, _, _, lv, lc, lvr, lcr, seed, bits, delay = _SETUP.unpack_from(data)
    if not all(math.isfinite(v) for v in (lv, lc, lvr, lcr)):
        raise ProtocolError("nan", "non-finite value in setup")
    return Setup(session, lv, lc, lvr, lcr, seed, bits, delay)


def message_type(data: bytes) -> int | None:
    """The ``type`` byte of a datagram that starts like one of ours (magic, version), else None."""
    if len(data) >= 4 and data[:2] == MAGIC and data[2] == VERSION:
        return data[3]
    return None


def status_names(status: int) -> list[str]:
    """The names of the status bits set in ``status``."""
    return [name for bit, name in _STATUS_NAMES.items() if status & bit]
