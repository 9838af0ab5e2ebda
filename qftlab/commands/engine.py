"""``qftlab engine``: run one experiment locally (``--run spec.json``) or serve a backend
(``--backend URL --token-file F --rig ...``): register, claim, run, stream, finish.

Both paths use the same `rt_engine.engine.executor.RunExecutor`; serving a backend is
`rt_engine.engine.worker.Worker`. Exit codes: 0 completed (or a served backend stopped by
SIGTERM), 1 run aborted/failed, 2 bad input (one line).
"""

from __future__ import annotations

import json
import os
import signal
import socket
import time
from pathlib import Path

from qftlab.commands._common import CliError, read_token_file

__all__ = ["add_parser", "run"]


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("engine", help="the real-time engine: a local run or a backend's worker",
                              description=__doc__.splitlines()[0])
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--run", metavar="SPEC.json", help="run one experiment spec locally and write its results")
    g.add_argument("--backend", metavar="URL", help="serve this backend (engine API, contract section 3)")
    p.add_argument("--out", metavar="DIR",
                   help="results directory for --run (default ./var/engine/run-<time>)")
    p.add_argument("--token-file", metavar="F", help="file holding the engine token (with --backend)")
    p.add_argument("--rig", default="virtual",
                   help="rigs to drive: KIND | NAME=KIND[:ARG], comma separated (default: virtual)")
    p.add_argument("--name", default=None, help="engine name advertised to the backend (default: host name)")
    p.add_argument("--work-dir", default="var/engine",
                   help="run directories and spill files (with --backend)")
    p.add_argument("--poll-s", type=float, default=0.5, help="claim poll interval when idle (default 0.5)")
    p.add_argument("--rt", action="store_true",
                   help="realtime runs: also pin the loop process to the last CPU, where it busy-waits "
                        "each step if that CPU is isolated (default: SCHED_FIFO 80 when permitted, not "
                        "pinned, sleep-spin)")
    p.add_argument("--no-rt", action="store_true",
                   help="realtime runs: no SCHED_FIFO, no pinning (a shared desktop)")
    p.add_argument("--pacing", choices=("auto", "spin", "sleep-spin"), default="auto",
                   help="realtime runs: busy-wait each whole step (spin: a core given to the loop), sleep "
                        "then spin its last 200 us (sleep-spin: a shared CPU), or auto (default): spin when "
                        "pinned (--rt) unless RT throttling would stop a SCHED_FIFO spinner on a CPU not "
                        "isolated, sleep-spin otherwise; the run's telemetry says which ran")
    p.add_argument("--no-csv", action="store_true", help="do not write signals.csv")
    p.add_argument("--no-command-channel", action="store_true",
                   help="with --backend: do not keep the backend's command channel open (e-stops then "
                        "arrive only in the replies to the samples/heartbeat posts)")
    p.set_defaults(func=run)


def _rt_options(args):
    from rt_engine.engine.executor import RtOptions

    # what a process can set for itself: SCHED_FIFO for the loop process where permitted (root or
    # CAP_SYS_NICE / an rtprio limit; the telemetry's "rt" says what took effect); pinning only on
    # request, since two engines on one box pinned to the same CPU would take turns
    pacing = getattr(args, "pacing", "auto")
    if args.no_rt:
        return RtOptions(pacing=pacing)
    if not args.rt:
        return RtOptions(fifo_priority=80, pacing=pacing)
    return RtOptions(cpu=max(os.sched_getaffinity(0)), fifo_priority=80, pacing=pacing)


def _rigs(args):
    from rt_engine.rigs.base import RigError, parse_rig_list

    try:
        return {r.name: r for r in parse_rig_list(args.rig)}
    except RigError as exc:
        raise CliError(str(exc)) from None


def run(args) -> int:
    if args.run:
        return _run_local(args)
    return _serve_backend(args)


def _run_local(args) -> int:
    from rt_engine.engine.executor import RunExecutor, RunState, prepare_run
    from rt_engine.engine.worker import pick_rig

    path = Path(args.run)
    try:
        spec = json.loads(path.read_text())
    except OSError as exc:
        raise CliError(f"--run: cannot read {path}: {exc.strerror or exc}") from None
    except json.JSONDecodeError as exc:
        raise CliError(f"--run: {path} is not valid JSON (line {exc.lineno}: {exc.msg})") from None
    rigs = _rigs(args)
    try:
        rig = pick_rig(rigs, spec)
        prep = prepare_run(spec, rig)
    except ValueError as exc:
        raise CliError(str(exc).splitlines()[0]) from None
    out = Path(args.out) if args.out else Path("var/engine") / time.strftime("run-%Y%m%d-%H%M%S")
    ex = RunExecutor(prep, rig, out, rt=_rt_options(args), write_csv=not args.no_csv)
    prev = signal.signal(signal.SIGTERM, lambda s, f: ex.request_estop("engine stopped (SIGTERM)"))
    try:
        res = ex.run()
    finally:
        signal.signal(signal.SIGTERM, prev)
        rig.close()
    summary = {"state": res.state.value, "reason": res.reason, "n_samples": res.n_samples, "out": str(out),
               "indices": res.indices, "missed_deadlines": res.telemetry.get("missed_deadlines")}
    print(json.dumps(summary, default=str), flush=True)
    return 0 if res.state is RunState.COMPLETED else 1


def _serve_backend(args) -> int:
    """Register with the backend and serve claimed runs until SIGTERM/SIGINT."""
    from rt_engine.engine.backend_client import BackendClient
    from rt_engine.engine.worker import StopSignal, Worker, WorkerError

    if not args.token_file:
        raise CliError("--token-file: required with --backend")
    token = read_token_file(args.token_file)
    if not args.poll_s > 0:
        raise CliError(f"--poll-s: must be > 0, got {args.poll_s}")
    rigs = _rigs(args)
    try:
        client = BackendClient(args.backend, token)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    stop = StopSignal()
    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    worker = Worker(client, rigs, args.name or socket.gethostname(), Path(args.work_dir),
                    rt=_rt_options(args), poll_s=args.poll_s, stop=stop,
                    command_channel=not args.no_command_channel)
    try:
        worker.serve()
    except WorkerError as exc:
        raise CliError(str(exc)) from None
    return 0
