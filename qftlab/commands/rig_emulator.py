"""``qftlab rig-emulator --port N``: run the rig emulator (rig side of the wire protocol) until
SIGTERM/SIGINT; prints ``rig-emulator listening on HOST:PORT`` once ready.

Sensor realism (``--lvdt-noise-m``, ``--loadcell-noise-n``, ``--adc-bits``, ``--delay-steps`` /
``--delay-ms``, ``--seed``) is a property of the rig, as on real hardware; an engine may still
set up a session's sensors itself with the protocol's Setup message (revision 1.1) unless
``--no-setup`` is given (docs/rig-protocol.md, "Sensor realism").
"""

from __future__ import annotations

import math
import os
import signal
import sys

from qftlab.commands._common import CliError

__all__ = ["add_parser", "run", "realism_from_args", "DEFAULT_RT_PRIORITY"]

# below the engine loop's 80: on one box the loop's deadline comes first, the emulator answers
# from the other CPU (and does not spin, so it never holds a CPU from the normal tasks)
DEFAULT_RT_PRIORITY = 70


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("rig-emulator", help="run the UDP rig emulator (damper + actuator models)",
                              description=__doc__.splitlines()[0])
    p.add_argument("--port", type=int, required=True, help="UDP port to listen on (0 = any free port)")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument("--watchdog-ms", type=float, default=10.0,
                   help="command watchdog: no valid command within this time -> safe state (default 10)")
    rt = p.add_mutually_exclusive_group()
    rt.add_argument("--rt-priority", type=int, default=None, metavar="P",
                    help=f"SCHED_FIFO priority P (1-99) where permitted (default {DEFAULT_RT_PRIORITY}: "
                         "a rig controller is a real-time task; at a normal priority a busy host starves "
                         "its replies)")
    rt.add_argument("--no-rt", action="store_true", help="stay under the normal scheduler")
    p.add_argument("--spin-us", type=float, default=0.0, metavar="U",
                   help="while armed, busy-poll this long after each command before blocking (default 0: "
                        "block; a spinning emulator takes a whole CPU during a run)")
    g = p.add_argument_group("sensor realism (the rig's own; same model as the virtual rig's spec.realism)")
    g.add_argument("--lvdt-noise-m", type=float, default=0.0, metavar="M",
                   help="std of white Gaussian noise on the LVDT (measured piston displacement), m")
    g.add_argument("--loadcell-noise-n", type=float, default=0.0, metavar="N",
                   help="std of white Gaussian noise on the load cell (damper force), N")
    g.add_argument("--adc-bits", type=int, default=None, metavar="B",
                   help="A/D resolution (2-32 bits) over +-range: measurements on a grid of 2 range / 2^B")
    g.add_argument("--lvdt-range-m", type=float, default=0.0127, metavar="M",
                   help="LVDT A/D full scale, +-M m (default 0.0127)")
    g.add_argument("--loadcell-range-n", type=float, default=3000.0, metavar="N",
                   help="load-cell A/D full scale, +-N N (default 3000)")
    d = g.add_mutually_exclusive_group()
    d.add_argument("--delay-steps", type=int, default=None, metavar="K",
                   help="extra transport delay of the commands, in loop steps (0-10000)")
    d.add_argument("--delay-ms", type=float, default=None, metavar="MS",
                   help="extra transport delay in ms, rounded to whole steps of each session's Ts (0-1000)")
    g.add_argument("--seed", type=int, default=0, metavar="S",
                   help="noise seed (0 .. 2^63-1): the noise of step k depends on (seed, k) only")
    g.add_argument("--no-setup", action="store_true",
                   help="ignore the engine's Setup messages (sensor settings from these options only, "
                        "as a real rig)")
    p.set_defaults(func=run)


def realism_from_args(args):
    """The rig's own `Realism` and extra delay in seconds (or None) from the options; a `CliError`
    names the first bad option."""
    from rt_engine.core.params import Realism

    def finite(name: str, v: float, lo: float, hi: float | None = None, open_lo: bool = False) -> float:
        ok = math.isfinite(v) and (v > lo if open_lo else v >= lo) and (hi is None or v <= hi)
        if not ok:
            rng = f"{'>' if open_lo else '>='} {lo:g}" + ("" if hi is None else f" and <= {hi:g}")
            raise CliError(f"{name}: must be a finite number {rng}, got {v!r}")
        return v

    def integer(name: str, v: int, lo: int, hi: int) -> int:
        if not lo <= v <= hi:
            raise CliError(f"{name}: must be an integer in [{lo}, {hi}], got {v}")
        return v

    lv = finite("--lvdt-noise-m", args.lvdt_noise_m, 0.0, 0.0127)
    lc = finite("--loadcell-noise-n", args.loadcell_noise_n, 0.0, 3000.0)
    lvr = finite("--lvdt-range-m", args.lvdt_range_m, 0.0, 1.0, open_lo=True)
    lcr = finite("--loadcell-range-n", args.loadcell_range_n, 0.0, 1e6, open_lo=True)
    bits = None if args.adc_bits is None else integer("--adc-bits", args.adc_bits, 2, 32)
    steps = 0 if args.delay_steps is None else integer("--delay-steps", args.delay_steps, 0, 10000)
    delay_s = None if args.delay_ms is None else finite("--delay-ms", args.delay_ms, 0.0, 1000.0) / 1e3
    seed = integer("--seed", args.seed, 0, 2**63 - 1)
    r = Realism(lvdt_noise_m=lv, loadcell_noise_n=lc, adc_bits=bits, extra_delay_steps=steps, seed=seed,
                lvdt_range_m=lvr, loadcell_range_n=lcr)
    return r, delay_s


def _describe(r, delay_s, no_setup: bool) -> str:
    parts = []
    if r.lvdt_noise_m:
        parts.append(f"LVDT noise {r.lvdt_noise_m:g} m")
    if r.loadcell_noise_n:
        parts.append(f"load-cell noise {r.loadcell_noise_n:g} N")
    if r.adc_bits:
        parts.append(f"A/D {r.adc_bits} bits over +-{r.lvdt_range_m:g} m / +-{r.loadcell_range_n:g} N")
    if delay_s is not None:
        parts.append(f"delay {delay_s * 1e3:g} ms")
    elif r.extra_delay_steps:
        parts.append(f"delay {r.extra_delay_steps} steps")
    if parts:
        parts.append(f"seed {r.seed}")
    sensors = ", ".join(parts) if parts else "ideal sensors"
    return sensors + ("; engine Setup ignored" if no_setup else "")


def run(args) -> int:
    from rt_engine.rigs.emulator import RigEmulator

    realism, delay_s = realism_from_args(args)
    if args.rt_priority is not None and not 1 <= args.rt_priority <= 99:
        raise CliError(f"--rt-priority: must be in 1..99, got {args.rt_priority}")
    if not (0 <= args.port <= 65535):
        raise CliError(f"--port: must be in 0..65535, got {args.port}")
    if not (math.isfinite(args.watchdog_ms) and args.watchdog_ms > 0):
        raise CliError(f"--watchdog-ms: must be > 0, got {args.watchdog_ms}")
    if not (math.isfinite(args.spin_us) and 0 <= args.spin_us <= 1e6):
        raise CliError(f"--spin-us: must be a number of microseconds in [0, 1e6], got {args.spin_us}")
    try:
        emu = RigEmulator(args.host, args.port, args.watchdog_ms, realism=realism, delay_s=delay_s,
                          accept_setup=not args.no_setup, spin_us=args.spin_us)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    try:
        host, port = emu.bind()
    except OSError as exc:
        raise CliError(f"--port: cannot bind {args.host}:{args.port}: {exc.strerror or exc}") from None

    emu.warm_up()
    rt = ", normal scheduler"
    prio = None if args.no_rt else (args.rt_priority or DEFAULT_RT_PRIORITY)
    if prio is not None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
            rt = f", SCHED_FIFO {prio}"
        except (OSError, AttributeError) as exc:
            why = exc.strerror if isinstance(exc, OSError) else exc
            rt = f", SCHED_FIFO {prio} not permitted ({why}): normal scheduler"

    def _stop(signum, frame):
        emu.stop_event.set()

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    print(f"rig-emulator listening on {host}:{port} (watchdog {args.watchdog_ms:g} ms{rt}; "
          f"{_describe(realism, delay_s, args.no_setup)})", flush=True)
    try:
        emu.serve_forever()
    finally:
        emu.close()
        c = emu.counters
        print("rig-emulator stopped: " + ", ".join(f"{k}={v}" for k, v in c.items())
              + f", last_seq={emu.last_seq}", file=sys.stderr, flush=True)
    return 0
