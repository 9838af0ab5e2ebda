"""``qftlab rig-emulator --port N``: run the rig emulator (rig side of the wire protocol) until
SIGTERM/SIGINT; prints ``rig-emulator listening on HOST:PORT`` once ready."""

from __future__ import annotations

import os
import signal
import sys

__all__ = ["add_parser", "run"]


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("rig-emulator", help="run the UDP rig emulator (damper + actuator models)",
                              description=__doc__.splitlines()[0])
    p.add_argument("--port", type=int, required=True, help="UDP port to listen on (0 = any free port)")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument("--watchdog-ms", type=float, default=10.0,
                   help="command watchdog: no valid command within this time -> safe state (default 10)")
    p.add_argument("--rt-priority", type=int, default=None, metavar="P",
                   help="run under SCHED_FIFO priority P (1-99) if permitted (a rig controller is a "
                        "real-time task)")
    p.set_defaults(func=run)


def run(args) -> int:
    from qftlab.cli import CliError
    from rt_engine.rigs.emulator import RigEmulator

    try:
        emu = RigEmulator(args.host, args.port, args.watchdog_ms)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    try:
        host, port = emu.bind()
    except OSError as exc:
        raise CliError(f"--port: cannot bind {args.host}:{args.port}: {exc.strerror or exc}") from None

    emu.warm_up()
    rt = ""
    if args.rt_priority is not None:
        if not 1 <= args.rt_priority <= 99:
            raise CliError(f"--rt-priority: must be in 1..99, got {args.rt_priority}")
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.rt_priority))
            rt = f", SCHED_FIFO {args.rt_priority}"
        except (OSError, AttributeError) as exc:
            rt = f", SCHED_FIFO not permitted: {exc}"

    def _stop(signum, frame):
        emu.stop_event.set()

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    print(f"rig-emulator listening on {host}:{port} (watchdog {args.watchdog_ms:g} ms{rt})", flush=True)
    try:
        emu.serve_forever()
    finally:
        emu.close()
        c = emu.counters
        print("rig-emulator stopped: " + ", ".join(f"{k}={v}" for k, v in c.items()), file=sys.stderr,
              flush=True)
    return 0
