"""``qftlab engine``: run one experiment locally (``--run spec.json``) or serve a backend
(``--backend URL --token-file F --rig ...``): register, claim, run, stream, finish.

Both paths use the same `rt_engine.engine.RunExecutor`. Exit codes: 0 completed (or a served
backend stopped by SIGTERM), 1 run aborted/failed, 2 bad input (one line).
"""

from __future__ import annotations

import json
import signal
import socket
import sys
import threading
import time
from pathlib import Path

__all__ = ["add_parser", "run", "serve_backend", "execute_job"]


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
                   help="realtime runs: also pin the loop process to the last CPU (default: SCHED_FIFO 80 "
                        "when permitted, not pinned)")
    p.add_argument("--no-rt", action="store_true",
                   help="realtime runs: no SCHED_FIFO, no pinning (a shared desktop)")
    p.add_argument("--no-csv", action="store_true", help="do not write signals.csv")
    p.set_defaults(func=run)


def _rt_options(args):
    import os

    from rt_engine.engine import RtOptions

    # what a process can set for itself: SCHED_FIFO for the loop process where permitted (root or
    # CAP_SYS_NICE / an rtprio limit; the telemetry's "rt" says what took effect); pinning only on
    # request, since two engines on one box pinned to the same CPU would take turns
    if args.no_rt:
        return RtOptions()
    if not args.rt:
        return RtOptions(fifo_priority=80)
    return RtOptions(cpu=max(os.sched_getaffinity(0)), fifo_priority=80)


def _rigs(args):
    from qftlab.cli import CliError
    from rt_engine.rigs.base import RigError, parse_rig_list

    try:
        return {r.name: r for r in parse_rig_list(args.rig)}
    except RigError as exc:
        raise CliError(str(exc)) from None


def _pick_rig(rigs: dict, spec: dict):
    name = spec.get("rig", "virtual") if isinstance(spec, dict) else "virtual"
    if name not in rigs:
        raise ValueError(f"rig: {name!r} is not driven by this engine (rigs: {', '.join(rigs)})")
    return rigs[name]


def run(args) -> int:
    if args.run:
        return _run_local(args)
    return serve_backend(args)


def _run_local(args) -> int:
    from qftlab.cli import CliError
    from rt_engine.engine import RunExecutor, RunState, prepare_run

    path = Path(args.run)
    try:
        spec = json.loads(path.read_text())
    except OSError as exc:
        raise CliError(f"--run: cannot read {path}: {exc.strerror or exc}") from None
    except json.JSONDecodeError as exc:
        raise CliError(f"--run: {path} is not valid JSON (line {exc.lineno}: {exc.msg})") from None
    rigs = _rigs(args)
    try:
        rig = _pick_rig(rigs, spec)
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


# -- backend worker ----------------------------------------------------------------------------
class _PreparingHeartbeat:
    """Heartbeats for a claimed run while it is being prepared (record, parameters, envelope
    check), so a slow preparation on a busy machine is not mistaken for a dead engine."""

    def __init__(self, client, engine_id: int, run_id: int, period_s: float = 1.0):
        self._args = (client, engine_id, run_id, period_s)
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._beat, name=f"prep-heartbeat-{run_id}", daemon=True)

    def _beat(self):
        from rt_engine.engine_client import BackendError, BackendUnavailable

        client, engine_id, run_id, period_s = self._args
        while not self._done.wait(period_s):
            try:
                client.heartbeat(engine_id, run_id, 0.0, 0)
            except (BackendUnavailable, BackendError):
                pass

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._done.set()
        self._thread.join(timeout=5.0)
        return False


def execute_job(client, engine_id: int, job: dict, rigs: dict, work_dir: Path, rt=None, stop=None) -> dict:
    """Run one claimed job end to end and report it; returns the finish payload sent."""
    from rt_engine.engine import RunExecutor, prepare_run
    from rt_engine.engine_client import BackendError, BackendUnavailable, RunUploader
    from rt_engine.model.ground_motion import GroundMotion

    run_id = int(job["run_id"])
    spec = job.get("spec") or {}
    try:
        with _PreparingHeartbeat(client, engine_id, run_id):
            rec = job.get("record")
            record = None
            if rec:
                record = GroundMotion(str(rec.get("name", "record")), rec["dt"], rec["accel_g"],
                                      spec.get("scale", 0.4) if isinstance(spec, dict) else 0.4)
            rig = _pick_rig(rigs, spec)
            prep = prepare_run(spec, rig, record)
    except (ValueError, KeyError, TypeError) as exc:
        payload = {"state": "failed", "reason": f"refused: {exc}", "trip_step": None, "n_samples": 0,
                   "indices": {}, "telemetry": {}}
        _finish(client, run_id, payload, stop)
        return payload
    if stop is not None and stop.event.is_set():
        payload = {"state": "failed", "reason": "engine stopped before the run started", "trip_step": None,
                   "n_samples": 0, "indices": {}, "telemetry": {}}
        _finish(client, run_id, payload, stop)
        return payload
    from rt_engine.spill_resume import remove_sidecar, write_sidecar

    uploader = RunUploader(client, engine_id, run_id)
    run_dir = work_dir / f"run-{run_id}"
    # the sidecar lets a restarted engine upload what this process could not (rt_engine.spill_resume)
    write_sidecar(run_dir, run_id, engine_id, client.base)
    ex = RunExecutor(prep, rig, run_dir, uploader=uploader, rt=rt, write_csv=False)
    if stop is not None:
        stop.executor = ex
    try:
        res = ex.run()
    except (BackendUnavailable, BackendError) as exc:   # could not even start the run on the backend
        remove_sidecar(run_dir)
        payload = {"state": "failed", "reason": f"run not started: {exc}", "trip_step": None,
                   "n_samples": 0, "indices": {}, "telemetry": {}}
        _finish(client, run_id, payload, stop, give_up_s=10.0)
        return payload
    finally:
        if stop is not None:
            stop.executor = None
    payload = res.finish_payload()
    _finish(client, run_id, payload, stop)
    if ex.uploaded >= res.n_samples:
        remove_sidecar(run_dir)
        if ex.spill_path.exists():
            ex.spill_path.unlink()
    return payload


def _finish(client, run_id: int, payload: dict, stop=None, give_up_s: float = 600.0):
    """Deliver the finish call, retrying while the backend is away (shorter once stopping)."""
    from rt_engine.engine_client import BackendError, BackendUnavailable

    t0 = time.monotonic()
    delay = 0.1
    body = _finite(json.loads(json.dumps(payload, default=_json_default)))
    while True:
        try:
            return client.finish(run_id, body)
        except BackendError as exc:
            sys.stderr.write(f"qftlab engine: run {run_id}: finish refused: {exc}\n")
            return None
        except BackendUnavailable:
            limit = 5.0 if stop is not None and stop.event.is_set() else give_up_s
            if time.monotonic() - t0 > limit:
                sys.stderr.write(f"qftlab engine: run {run_id}: finish not delivered, backend unavailable\n")
                return None
            time.sleep(delay)
            delay = min(2.0, delay * 2)


def _finite(o):
    """NaN/inf -> None everywhere (strict JSON for the backend)."""
    import math

    if isinstance(o, float) and not math.isfinite(o):
        return None
    if isinstance(o, dict):
        return {k: _finite(v) for k, v in o.items()}
    if isinstance(o, list):
        return [_finite(v) for v in o]
    return o


def _json_default(o):
    import math

    import numpy as np

    if isinstance(o, np.generic):
        o = o.item()
    if isinstance(o, float) and not math.isfinite(o):
        return None
    return o if not isinstance(o, np.ndarray) else o.tolist()


class _Stop:
    def __init__(self):
        self.event = threading.Event()
        self.executor = None

    def __call__(self, signum, frame):
        self.event.set()
        ex = self.executor
        if ex is not None:
            ex.request_estop("engine stopped (SIGTERM)")
            if ex.uploader is not None:   # stopping: don't wait minutes for an absent backend
                ex.uploader.give_up_s = min(ex.uploader.give_up_s, 5.0)


def warm_up() -> float:
    """Load (or compile) the numba kernels before taking work, so that the first claimed run does
    not spend seconds compiling between claim and start — long enough, on a busy machine, for
    the backend to declare the engine's heartbeat lost. Returns the seconds it took."""
    import numpy as np

    from rt_engine.channels import N_CHANNELS
    from rt_engine.hybrid import PartitionedStepper, Stepper, Substructure
    from rt_engine.params import SimulationParams

    t0 = time.monotonic()
    ag = np.zeros(8)
    for ctrl in ("clipped-qft", "model-qft", "uncontrolled"):
        p = SimulationParams(controller=ctrl)
        st = Stepper(p, ag)
        st.run(np.empty((st.n_steps, N_CHANNELS)))
        ps = PartitionedStepper(p, ag)
        ps.command()
        ps.advance(0.0, 0.0, np.empty(N_CHANNELS))
    Substructure(SimulationParams()).step(0.0, 0.0)
    return time.monotonic() - t0


def serve_backend(args) -> int:
    """Register with the backend and serve claimed runs until SIGTERM/SIGINT."""
    from qftlab.cli import CliError
    from rt_engine.engine_client import BackendClient, BackendError, BackendUnavailable

    if not args.token_file:
        raise CliError("--token-file: required with --backend")
    try:
        token = Path(args.token_file).read_text().strip()
    except OSError as exc:
        raise CliError(f"--token-file: cannot read {args.token_file}: {exc.strerror or exc}") from None
    if not token:
        raise CliError(f"--token-file: {args.token_file} is empty")
    if not args.poll_s > 0:
        raise CliError(f"--poll-s: must be > 0, got {args.poll_s}")
    rigs = _rigs(args)
    try:
        client = BackendClient(args.backend, token)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    stop = _Stop()
    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    name = args.name or socket.gethostname()
    work = Path(args.work_dir)
    rt = _rt_options(args)
    warm_s = warm_up()
    print(f"engine kernels ready in {warm_s:.1f} s", flush=True)
    delay = 0.2
    engine_id = None
    while engine_id is None and not stop.event.is_set():
        try:
            engine_id = client.register(name, [r.describe() for r in rigs.values()])
        except BackendUnavailable:
            stop.event.wait(delay)
            delay = min(5.0, delay * 2)
        except BackendError as exc:
            raise CliError(f"--backend: registration refused: {exc}") from None
    if engine_id is None:
        return 0
    print(f"engine registered as {engine_id}", flush=True)
    from rt_engine.spill_resume import resume_at_startup

    # rows a previous process of this engine spilled but could not upload (killed mid-run)
    resume_at_startup(client, engine_id, work, stop.event, idle=lambda: stop.executor is None)
    next_hb = 0.0
    while not stop.event.is_set():
        try:
            job = client.claim(engine_id)
        except BackendUnavailable:
            stop.event.wait(min(5.0, args.poll_s * 4))
            continue
        except BackendError as exc:
            sys.stderr.write(f"qftlab engine: claim refused: {exc}\n")
            stop.event.wait(args.poll_s * 4)
            continue
        if job:
            try:
                payload = execute_job(client, engine_id, job, rigs, work, rt, stop)
            except Exception as exc:  # noqa: BLE001 - one bad run must not take the engine down
                sys.stderr.write(f"qftlab engine: run {job.get('run_id')}: {type(exc).__name__}: {exc}\n")
                continue
            print(f"run {job.get('run_id')} {payload['state']}"
                  + (f": {payload['reason']}" if payload.get("reason") else ""), flush=True)
            continue
        if time.monotonic() >= next_hb:
            try:
                client.heartbeat(engine_id, None, 0.0, 0)
            except (BackendUnavailable, BackendError):
                pass
            next_hb = time.monotonic() + 1.0
        stop.event.wait(args.poll_s)
    for r in rigs.values():
        r.close()
    client.close()
    return 0
