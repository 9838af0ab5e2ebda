"""The rig wire protocol: versioned, fixed-size, little-endian binary UDP messages with a session
id, sequence numbers and a CRC-32 trailer (documented for rig implementers in docs/rig-protocol.md).

Engine -> rig, once per loop step: ``Command`` (desired piston displacement, damper voltage, flags).
Rig -> engine, in reply: ``Measurement`` (echo of session and seq, status bits, measured piston
displacement, load-cell force, and the rig's diagnostics).
"""

from __future__ import annotations

import math
import struct
import zlib
from dataclasses import dataclass

__all__ = [
    "VERSION", "MAGIC", "TYPE_COMMAND", "TYPE_MEASUREMENT",
    "FLAG_ESTOP", "FLAG_HOLD", "FLAG_ARM", "FLAG_END",
    "STATUS_ARMED", "STATUS_SAFE", "STATUS_WATCHDOG", "STATUS_ESTOP", "STATUS_HOLD", "STATUS_FAULT",
    "COMMAND_SIZE", "MEASUREMENT_SIZE", "Command", "Measurement", "ProtocolError",
    "encode_command", "decode_command", "encode_measurement", "decode_measurement", "status_names",
]

MAGIC = b"QF"
VERSION = 1
TYPE_COMMAND = 1
TYPE_MEASUREMENT = 2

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

_STATUS_NAMES = {
    STATUS_ARMED: "armed", STATUS_SAFE: "safe", STATUS_WATCHDOG: "watchdog",
    STATUS_ESTOP: "estop", STATUS_HOLD: "hold", STATUS_FAULT: "fault",
}

# header: magic(2s) version(B) type(B) session(I) seq(I) flags|status(I)
_HEADER = "<2sBBIII"
_CMD = struct.Struct(_HEADER + "ddd")          # t, xp_des, v_cmd            (+ crc)
_MEAS = struct.Struct(_HEADER + "dddddd")      # xp, f, xp_cmd, vp, u_f, z   (+ crc)
_CRC = struct.Struct("<I")
COMMAND_SIZE = _CMD.size + 4        # 44 bytes
MEASUREMENT_SIZE = _MEAS.size + 4   # 68 bytes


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


def status_names(status: int) -> list[str]:
    """The names of the status bits set in ``status``."""
    return [name for bit, name in _STATUS_NAMES.items() if status & bit]
