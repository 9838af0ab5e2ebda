"""A misbehaving rig for the network-rig tests, run as its own process: ``python fake_rig.py``.

Answers each command with xp = xp_des, f = 100 V-scaled, but at given steps sends garbage, bad-CRC,
NaN, replayed, out-of-order and wrong-session datagrams (then, except at LATE_STEP, the valid reply);
from SILENT_FROM on it sends only garbage. Prints ``fake-rig listening on 127.0.0.1:PORT``.
"""

from __future__ import annotations

import socket
import sys

from rt_engine.rigs import protocol as P

GARBAGE, BADCRC, NAN, REPLAY, LATE_STEP, STALE, FUTURE, SILENT_FROM = 10, 20, 30, 40, 60, 70, 80, 100


def main() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    print(f"fake-rig listening on 127.0.0.1:{s.getsockname()[1]}", flush=True)
    replies: dict[int, bytes] = {}
    while True:
        data, addr = s.recvfrom(2048)
        try:
            c = P.decode_command(data)
        except P.ProtocolError:
            continue
        if c.flags & P.FLAG_END:
            s.sendto(P.encode_measurement(c.session, c.seq, P.STATUS_HOLD, 0.0, 0.0), addr)
            continue
        status = P.STATUS_ARMED
        good = P.encode_measurement(c.session, c.seq, status, c.xp_des, 100.0 * c.v_cmd, c.xp_des, 0.0,
                                    c.v_cmd, 0.0)
        replies[c.seq] = good
        k = c.seq
        if c.flags & (P.FLAG_HOLD | P.FLAG_ARM) or k < SILENT_FROM:
            if k == GARBAGE:
                s.sendto(b"\x00garbage\xff" * 3, addr)
            elif k == BADCRC:
                s.sendto(good[:-1] + bytes([good[-1] ^ 1]), addr)
            elif k == NAN:
                s.sendto(P.encode_measurement(c.session, k, status, float("nan"), 1.0), addr)
            elif k == REPLAY:
                # the replies of the last 10 steps again: one the engine took is a replay; only one
                # (k - 1) was flaky, since on a loaded box that step's reply can miss its window
                # (then it counts as out of order, not replayed: CI saw replayed == 0)
                for j in range(1, 11):
                    s.sendto(replies[k - j], addr)
            elif k == LATE_STEP + 1:
                s.sendto(replies[LATE_STEP], addr)   # the missed step's reply, too late
            elif k == STALE:
                s.sendto(P.encode_measurement(c.session ^ 0xFFFF, k, status, 0.0, 0.0), addr)
            elif k == FUTURE:
                s.sendto(P.encode_measurement(c.session, k + 5, status, 0.0, 0.0), addr)
            if k != LATE_STEP or c.flags & P.FLAG_ARM:
                s.sendto(good, addr)
        else:
            s.sendto(b"noise", addr)


if __name__ == "__main__":
    sys.exit(main())
