"""The wire protocol: layout, CRC-32, and every kind of bad datagram rejected with its kind."""

from __future__ import annotations

import math
import struct
import zlib
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from rt_engine.rigs import protocol as P

u32 = st.integers(0, 2**32 - 1)
fin = st.floats(allow_nan=False, allow_infinity=False, width=64)


def test_sizes_and_layout_match_the_document():
    data = P.encode_command(0x01020304, 5, P.FLAG_ARM, 0.0005, -0.001, 2.5)
    assert len(data) == P.COMMAND_SIZE == 44
    assert data[:4] == b"QF\x01\x01"
    assert struct.unpack_from("<III", data, 4) == (0x01020304, 5, P.FLAG_ARM)
    assert struct.unpack_from("<ddd", data, 16) == (0.0005, -0.001, 2.5)
    assert struct.unpack_from("<I", data, 40)[0] == zlib.crc32(data[:40])
    m = P.encode_measurement(9, 5, P.STATUS_ARMED, 1e-3, 250.0, 1.1e-3, 0.01, 2.0, 0.5)
    assert len(m) == P.MEASUREMENT_SIZE == 68 and m[3] == P.TYPE_MEASUREMENT


def test_crc_is_the_ieee_crc32():
    assert zlib.crc32(b"123456789") == 0xCBF43926   # the check value quoted in docs/rig-protocol.md


@given(u32, u32, u32, fin, fin, fin)
def test_command_roundtrip(session, seq, flags, t, xp, v):
    c = P.decode_command(P.encode_command(session, seq, flags, t, xp, v))
    assert (c.session, c.seq, c.flags, c.t, c.xp_des, c.v_cmd) == (session, seq, flags, t, xp, v)


@given(u32, u32, u32, fin, fin)
def test_measurement_roundtrip(session, seq, status, xp, f):
    m = P.decode_measurement(P.encode_measurement(session, seq, status, xp, f))
    assert (m.session, m.seq, m.status, m.xp, m.f) == (session, seq, status, xp, f)
    assert math.isnan(m.z)


def _flip(data: bytes, i: int) -> bytes:
    return data[:i] + bytes([data[i] ^ 0x10]) + data[i + 1:]


GOOD = P.encode_measurement(1, 2, 0, 0.001, 10.0)


@pytest.mark.parametrize("data,kind", [
    (b"", "size"), (b"hello world", "size"), (GOOD + b"\0", "size"),
    (b"XX" + GOOD[2:], "magic"),
    (GOOD[:2] + b"\x02" + GOOD[3:], "version"),
    (P.encode_command(1, 2, 0, 0, 0, 0) + bytes(24), "type"),
    (_flip(GOOD, 30), "crc"), (_flip(GOOD, 67), "crc"),
    (P.encode_measurement(1, 2, 0, math.nan, 1.0), "nan"),
    (P.encode_measurement(1, 2, 0, 0.0, math.inf), "nan"),
], ids=["empty", "short", "long", "magic", "version", "type", "crc-body", "crc-trailer", "nan", "inf"])
def test_bad_measurements_are_rejected_with_their_kind(data, kind):
    with pytest.raises(P.ProtocolError) as exc:
        P.decode_measurement(data)
    assert exc.value.kind == kind


def test_bad_version_and_type_are_checked_before_the_crc():
    # a valid CRC over a wrong version is still a version error (so a lab sees the real problem)
    body = bytearray(GOOD[:-4])
    body[2] = 2
    data = bytes(body) + struct.pack("<I", zlib.crc32(bytes(body)))
    with pytest.raises(P.ProtocolError) as exc:
        P.decode_measurement(data)
    assert exc.value.kind == "version"


def test_nan_command_rejected():
    with pytest.raises(P.ProtocolError) as exc:
        P.decode_command(P.encode_command(1, 1, 0, 0.0, math.nan, 0.0))
    assert exc.value.kind == "nan"


def test_status_names():
    assert P.status_names(P.STATUS_ARMED | P.STATUS_SAFE | P.STATUS_WATCHDOG) == ["armed", "safe", "watchdog"]
    assert P.status_names(0) == []


def test_the_documented_example_bytes():
    doc = (Path(__file__).resolve().parents[2] / "docs" / "rig-protocol.md").read_text()
    arm = P.encode_command(0x1234ABCD, 0, P.FLAG_ARM, 0.0005, 0.0, 0.0)
    step = P.encode_command(0x1234ABCD, 1, 0, 0.0, 0.001, 5.0)
    ans = P.encode_measurement(0x1234ABCD, 0, P.STATUS_ARMED, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    for data in (arm, step, ans):
        assert data[-4:].hex(" ").upper() in doc
    assert arm[16:24].hex(" ").upper() in doc and step[24:40].hex(" ").upper()[:23] in doc


@given(st.binary(max_size=200))
def test_random_bytes_never_crash_the_decoders(data):
    for decode in (P.decode_measurement, P.decode_command):
        try:
            decode(data)
        except P.ProtocolError as exc:
            assert exc.kind in {"size", "magic", "version", "type", "crc", "nan"}


@given(st.binary(min_size=P.MEASUREMENT_SIZE - 4, max_size=P.MEASUREMENT_SIZE - 4))
def test_any_sealed_body_decodes_or_names_its_problem(body):
    data = body + zlib.crc32(body).to_bytes(4, "little")
    try:
        m = P.decode_measurement(data)
    except P.ProtocolError as exc:
        assert exc.kind in {"magic", "version", "type", "nan"}
    else:
        assert math.isfinite(m.xp) and math.isfinite(m.f)
