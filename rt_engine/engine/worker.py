"""The engine's job as a backend's worker: warm up, register, claim runs for its rigs, execute each
one end to end (prepare, run, stream, finish) and report it, until told to stop.

Every claimed run ends in a `JobResult`, whatever happened to it (completed, tripped, refused at
preparation, not started because the backend was away); the finish payload sent to the backend is
its ``payload``. `qftlab engine --backend` only parses its arguments and calls `Worker.serve`.
"""

from __future__ import annotations

import json
import math
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rt_engine.core.channels import N_CHANNELS
from rt_engine.core.model.ground_motion import GroundMotion
from rt_engine.engine.backend_client import BackendError, BackendUnavailable, RunUploader
from rt_engine.engine.checkout import git_commit
from rt_engine.engine.command_channel import CommandChannel, EstopBoard
from rt_engine.engine.executor import RunExecutor, prepare_run
from rt_engine.engine.spill_resume import remove_sidecar, resume_at_startup, write_sidecar

__all__ = ["JobResult", "StopSignal", "Worker", "WorkerError", "execute_job", "pick_rig", "warm_up"]


CHANNEL_SWITCH_S = 5e-4   # the interpreter's switch interval while serving (see Worker.serve)


class WorkerError(ValueError):
    """The worker cannot serve (e.g. the backend refused its registration)."""


@dataclass
class JobResult:
    """How one claimed run ended: ``state`` is the run's final state as reported to the backend
    (``completed``/``aborted``/``failed``); ``payload`` the finish body sent (or that could not be
    delivered: ``delivered`` False)."""

    run_id: int
    state: str
    reason: str | None
    payload: dict = field(repr=False)
    delivered: bool = True

    @property
    def refused(self) -> bool:
        """The engine refused the spec at preparation (bad input or outside the rig's limits)."""
        return self.payload.get("fail_cause") == "engine_refused"


class StopSignal:
    """What SIGTERM/SIGINT set: stop claiming, e-stop the running executor, give up retries soon."""

    def __init__(self):
        self.event = threading.Event()
        self.executor = None

    def __call__(self, signum=None, frame=None):
        self.event.set()
        ex = self.executor
        if ex is not None:
            ex.request_estop("engine stopped (SIGTERM)", source="signal")
            if ex.uploader is not None:   # stopping: don't wait minutes for an absent backend
                ex.uploader.give_up_s = min(ex.uploader.give_up_s, 5.0)


def pick_rig(rigs: dict, spec: dict):
    """The rig a spec names (default ``virtual``) among the rigs this engine drives."""
    name = spec.get("rig", "virtual") if isinstance(spec, dict) else "virtual"
    if name not in rigs:
        raise ValueError(f"rig: {name!r} is not driven by this engine (rigs: {', '.join(rigs)})")
    return rigs[name]


class _PreparingHeartbeat:
    """Heartbeats for a claimed run while it is being prepared (record, parameters, envelope
    check), so a slow preparation on a busy machine is not mistaken for a dead engine."""

    def __init__(self, client, engine_id: int, run_id: int, period_s: float = 1.0):
        self._args = (client, engine_id, run_id, period_s)
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._beat, name=f"prep-heartbeat-{run_id}", daemon=True)

    def _beat(self):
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


def _not_run(reason: str, fail_cause: str = "engine_error", state: str = "failed") -> dict:
    return {"state": state, "reason": reason, "fail_cause": fail_cause if state == "failed" else None,
            "trip_step": None, "n_samples": 0, "indices": {}, "telemetry": {}}


def execute_job(client, engine_id: int, job: dict, rigs: dict, work_dir: Path, rt=None,
                stop: StopSignal | None = None, software: dict | None = None,
                estops: EstopBoard | None = None) -> JobResult:
    """Run one claimed job end to end and report it to the backend. ``software``: what the engine
    knows of its own code (the git commit, `rt_engine.engine.checkout.git_commit`), added to the
    snapshot's ``software`` part.

    ``estops``: the e-stops heard on the command channel. One for this run that came while it
    was being prepared ends it ``aborted`` before the rig is touched; one that comes while it
    runs sets the executor's e-stop at once.

    Returns
    -------
    JobResult
        The outcome, for every path: refused at preparation, stopped before the start, e-stopped
        before the start, not started (backend away), or the executor's result.
    """
    run_id = int(job["run_id"])
    spec = job.get("spec") or {}
    try:
        with _PreparingHeartbeat(client, engine_id, run_id):
            rec = job.get("record")
            record = None
            if rec:
                record = GroundMotion(str(rec.get("name", "record")), rec["dt"], rec["accel_g"],
                                      spec.get("scale", 0.4) if isinstance(spec, dict) else 0.4)
            rig = pick_rig(rigs, spec)
            prep = prepare_run(spec, rig, record)
            prep.snapshot["software"].update(software or {})
    except (ValueError, KeyError, TypeError) as exc:
        return _report(client, run_id, _not_run(f"refused: {exc}", "engine_refused"), stop)
    if stop is not None and stop.event.is_set():
        return _report(client, run_id, _not_run("engine stopped before the run started"), stop)
    if estops is not None and (reason := estops.pending(run_id)) is not None:
        return _report(client, run_id, _not_run(f"{reason} (before the run started)", state="aborted"), stop)
    uploader = RunUploader(client, engine_id, run_id)
    run_dir = work_dir / f"run-{run_id}"
    # the sidecar lets a restarted engine upload what this process could not (spill_resume)
    write_sidecar(run_dir, run_id, engine_id, client.base)
    ex = RunExecutor(prep, rig, run_dir, uploader=uploader, rt=rt, write_csv=False)
    if stop is not None:
        stop.executor = ex
    if estops is not None:
        estops.attach(run_id, ex)   # an e-stop heard meanwhile is applied here
    try:
        res = ex.run()
    except (BackendUnavailable, BackendError) as exc:   # could not even start the run on the backend
        remove_sidecar(run_dir)
        return _report(client, run_id, _not_run(f"run not started: {exc}"), stop, give_up_s=10.0)
    finally:
        if estops is not None:
            estops.detach()
        if stop is not None:
            stop.executor = None
    result = _report(client, run_id, res.finish_payload(), stop)
    if ex.uploaded >= res.n_samples:
        remove_sidecar(run_dir)
        if ex.spill_path.exists():
            ex.spill_path.unlink()
    return result


def _report(client, run_id: int, payload: dict, stop=None, give_up_s: float = 600.0) -> JobResult:
    delivered = _finish(client, run_id, payload, stop, give_up_s) is not None
    return JobResult(run_id, payload["state"], payload.get("reason"), payload, delivered)


def _finish(client, run_id: int, payload: dict, stop=None, give_up_s: float = 600.0):
    """Deliver the finish call, retrying while the backend is away (shorter once stopping)."""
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
    if isinstance(o, float) and not math.isfinite(o):
        return None
    if isinstance(o, dict):
        return {k: _finite(v) for k, v in o.items()}
    if isinstance(o, list):
        return [_finite(v) for v in o]
    return o


def _json_default(o):
    if isinstance(o, np.generic):
        o = o.item()
    if isinstance(o, float) and not math.isfinite(o):
        return None
    return o if not isinstance(o, np.ndarray) else o.tolist()


def warm_up() -> float:
    """Load (or compile) the numba kernels before taking work, so that the first claimed run does
    not spend seconds compiling between claim and start — long enough, on a busy machine, for
    the backend to declare the engine's heartbeat lost. Returns the seconds it took."""
    from rt_engine.core.hybrid import PartitionedStepper, Stepper, Substructure
    from rt_engine.core.params import SimulationParams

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


class Worker:
    """One engine serving one backend: ``serve()`` runs until ``stop`` is set.

    Parameters
    ----------
    client : BackendClient
        The engine API client (holds the engine token).
    rigs : dict
        Rig name -> rig driver, the rigs this engine advertises and drives.
    name : str
        The engine name advertised at registration.
    work_dir : Path
        Run directories and spill files.
    rt : RtOptions, optional
        Real-time options for the paced loop.
    poll_s : float
        Claim poll interval when idle.
    stop : StopSignal, optional
        Set to stop (signal handlers call it).
    log : callable
        Where progress lines go (default: stdout, flushed).
    command_channel : bool
        Keep the backend's command channel open (e-stops pushed at once, `CommandChannel`);
        False leaves only the abort in the samples/heartbeat replies (the baseline of
        ``benchmarks/bench_estop.py``).
    """

    def __init__(self, client, rigs: dict, name: str, work_dir: Path, rt=None, poll_s: float = 0.5,
                 stop: StopSignal | None = None, log=None, command_channel: bool = True):
        self.client = client
        self.rigs = rigs
        self.name = name
        self.work_dir = Path(work_dir)
        self.rt = rt
        self.poll_s = poll_s
        self.stop = stop or StopSignal()
        self.log = log or (lambda line: print(line, flush=True))
        self.engine_id: int | None = None
        self.results: deque[JobResult] = deque(maxlen=256)   # the latest outcomes, bounded
        self.software: dict = {}   # the git commit, read at serve()
        self.estops = EstopBoard()
        self.use_channel = command_channel
        self.channel: CommandChannel | None = None

    def register(self) -> int | None:
        """Register (retrying while the backend is away); None if stopped first."""
        delay = 0.2
        while self.engine_id is None and not self.stop.event.is_set():
            try:
                self.engine_id = self.client.register(self.name, [r.describe() for r in self.rigs.values()])
            except BackendUnavailable:
                self.stop.event.wait(delay)
                delay = min(5.0, delay * 2)
            except BackendError as exc:
                raise WorkerError(f"--backend: registration refused: {exc}") from None
        return self.engine_id

    def serve(self) -> deque[JobResult]:
        """Warm up, register, resume spilled runs, then claim and execute until stopped."""
        warm_s = warm_up()
        self.log(f"engine kernels ready in {warm_s:.1f} s")
        self.software = git_commit()
        if self.register() is None:
            return self.results
        self.log(f"engine registered as {self.engine_id}")
        stop = self.stop
        # an e-stop heard on the channel's thread must not wait up to the default 5 ms for the
        # interpreter lock while the sender holds it (twice: the socket reader, then the handler)
        sys.setswitchinterval(min(sys.getswitchinterval(), CHANNEL_SWITCH_S))
        if self.use_channel:
            # SCHED_FIFO for its thread when the loop gets it too, just below the loop's priority
            fifo = getattr(self.rt, "fifo_priority", None)
            self.channel = CommandChannel(self.client.commands_url(self.engine_id), self.client.token,
                                          self.estops.estop, log=self.log,
                                          fifo_priority=None if fifo is None else max(1, fifo - 10)).start()
        # rows a previous process of this engine spilled but could not upload (killed mid-run)
        resume_at_startup(self.client, self.engine_id, self.work_dir, stop.event,
                          idle=lambda: stop.executor is None)
        next_hb = 0.0
        try:
            while not stop.event.is_set():
                if self._claim_and_run():
                    continue
                if time.monotonic() >= next_hb:
                    try:
                        self.client.heartbeat(self.engine_id, None, 0.0, 0)
                    except (BackendUnavailable, BackendError):
                        pass
                    next_hb = time.monotonic() + 1.0
                stop.event.wait(self.poll_s)
        finally:
            if self.channel is not None:
                self.channel.stop()
            for r in self.rigs.values():
                r.close()
            self.client.close()
        return self.results

    def _claim_and_run(self) -> bool:
        """Claim one job and run it; True if there was one (claim again at once)."""
        try:
            job = self.client.claim(self.engine_id)
        except BackendUnavailable:
            self.stop.event.wait(min(5.0, self.poll_s * 4))
            return False
        except BackendError as exc:
            sys.stderr.write(f"qftlab engine: claim refused: {exc}\n")
            self.stop.event.wait(self.poll_s * 4)
            return False
        if not job:
            return False
        try:
            res = execute_job(self.client, self.engine_id, job, self.rigs, self.work_dir, self.rt, self.stop,
                              self.software, self.estops)
        except Exception as exc:  # noqa: BLE001 - one bad run must not take the engine down
            sys.stderr.write(f"qftlab engine: run {job.get('run_id')}: {type(exc).__name__}: {exc}\n")
            return True
        self.results.append(res)
        self.log(f"run {res.run_id} {res.state}" + (f": {res.reason}" if res.reason else ""))
        return True
