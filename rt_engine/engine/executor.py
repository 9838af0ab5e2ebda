"""The run executor: one experiment on one rig, paced or fast, with safety and telemetry.

Parts of a run:

- **loop** (``_loop``): the fixed-step loop. A paced (realtime) run's loop runs in a forked child
  process of its own (``RtOptions.isolation = "process"``, `rt_engine.engine.loop_process`) so it never
  waits for the interpreter lock the writer and sender hold; the ring and the control words
  (head, tail, e-stop) are a memory-mapped file (``samples.ring``) both map. A fast run's loop is
  a thread. Absolute deadlines ``t0 + (k-1)*Ts`` on ``time.monotonic_ns``, waited for as
  ``RtOptions.pacing`` says (busy-wait the whole step, or sleep, then spin the last ``spin_us``);
  ``rig.step`` writes the sample row straight into a preallocated slot of the ring, published
  before the next step's command goes to the rig (so it survives a kill -9 of the engine); the
  safety monitor checks it; the e-stop word is checked every step. No I/O (besides the rig's
  own), no logging.
- **writer** (``_writer``): every 20 ms drains the ring to the run's spill file (raw float64
  rows, append only) -- so every sample is on local disk whatever the backend does.
- **sender** (``_sender``, backend runs only): uploads the spill file's rows to the backend in
  chunks from ``stored_until`` (idempotent by ``start``), heartbeats, and turns an abort answer
  into the e-stop word. A slow or absent backend only makes the upload lag. (A served engine
  also hears e-stops at once on its command channel, `rt_engine.engine.command_channel`, which
  sets the same word through `RunExecutor.request_estop`.)

The same executor serves ``qftlab engine --run`` (no uploader) and backend-driven runs.
"""

from __future__ import annotations

import ctypes
import dataclasses
import enum
import gc
import json
import math
import os
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rt_engine.core.channels import CHANNEL_NAMES, N_CHANNELS, csv_header
from rt_engine.core.safety import SafetyMonitor, Trip
from rt_engine.core.spec import MAX_DURATION_S, MODES, SPEC_KEYS, PreparedRun, SpecError, predict, prepare_run
from rt_engine.core.telemetry import StepTelemetry
from rt_engine.engine.loop_process import (
    ESTOP,
    ESTOP_DEADLINE_NS,
    ESTOP_SEEN_NS,
    HEAD,
    RING_FILE,
    SAFE_NS,
    TAIL,
    SharedBlock,
    run_forked,
)
from rt_engine.rigs.base import Rig, RigSetup, RigTrip

__all__ = ["RunState", "RtOptions", "RunResult", "RunExecutor", "apply_rt", "resolve_pacing",
           "spin_throttled", "rt_throttle_us", "isolated_cpus", "PACING_MODES",
           "SpecError", "PreparedRun", "prepare_run", "predict", "MODES", "SPEC_KEYS",
           "MAX_DURATION_S"]   # spec names re-exported

ROW_BYTES = N_CHANNELS * 8
CHUNK_S = 0.020
PACING_MODES = ("auto", "spin", "sleep-spin")


class RunState(enum.Enum):
    PREPARING = "preparing"
    RUNNING = "running"
    COMPLETED = "completed"
    ABORTED = "aborted"
    FAILED = "failed"


@dataclass
class RtOptions:
    """What the loop thread sets for itself. ``cpu``: pin the loop thread to this CPU;
    ``fifo_priority``: SCHED_FIFO priority (if permitted); ``gc_freeze``: gc.freeze + disable for
    the run; ``spin_us``: busy-wait the last part of each step; ``timerslack_ns``: prctl timer slack;
    ``switch_s``: the interpreter's GIL switch interval during a paced run in a thread (other
    threads give the GIL back to the loop within about this time); ``isolation``: where a paced
    run's loop runs, ``"process"`` (a forked child, the default) or ``"thread"``; ``pacing``: how
    the loop waits for each deadline, ``"spin"`` (busy-wait the whole step: no sleep, no wake-up
    latency, for a core given to the loop), ``"sleep-spin"`` (sleep, then spin the last
    ``spin_us``: a shared CPU gets the rest of the step) or ``"auto"`` (the default: ``spin`` when
    the loop is pinned to a CPU, ``sleep-spin`` otherwise)."""

    cpu: int | None = None
    fifo_priority: int | None = None
    gc_freeze: bool = True
    spin_us: float = 200.0
    timerslack_ns: int | None = 1
    switch_s: float = 2e-4
    isolation: str = "process"
    pacing: str = "auto"

    def __post_init__(self):
        if self.isolation not in ("process", "thread"):
            raise ValueError(f"isolation: must be 'process' or 'thread', got {self.isolation!r}")
        if self.pacing not in PACING_MODES:
            raise ValueError(f"pacing: must be one of {', '.join(PACING_MODES)}, got {self.pacing!r}")


def apply_rt(opts: RtOptions) -> dict:
    """Apply ``opts`` to the calling thread; returns what took effect (for the telemetry)."""
    got: dict = {}
    if opts.timerslack_ns is not None:
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            ok = libc.prctl(29, int(opts.timerslack_ns), 0, 0, 0) == 0   # PR_SET_TIMERSLACK
            got["timerslack_ns"] = opts.timerslack_ns if ok else None
        except (OSError, AttributeError):
            got["timerslack_ns"] = None
    if opts.cpu is not None:
        try:
            os.sched_setaffinity(0, {int(opts.cpu)})
            got["cpu"] = int(opts.cpu)
        except (OSError, ValueError) as exc:
            got["cpu"] = f"not set: {exc}"
    if opts.fifo_priority is not None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(opts.fifo_priority)))
            got["sched_fifo"] = int(opts.fifo_priority)
            got["rt_throttle_us"] = rt_throttle_us()
            got["isolated_cpus"] = isolated_cpus()
        except (OSError, AttributeError, ValueError) as exc:
            got["sched_fifo"] = f"not set: {exc}"
    return got


def rt_throttle_us() -> list[int] | None:
    """The kernel's RT throttling, ``[sched_rt_runtime_us, sched_rt_period_us]`` (runtime -1: off),
    or None where it cannot be read (not Linux)."""
    try:
        return [int(open(f"/proc/sys/kernel/sched_rt_{k}_us").read()) for k in ("runtime", "period")]
    except (OSError, ValueError):
        return None


def isolated_cpus() -> list[int] | None:
    """The CPUs the kernel keeps other tasks off (``isolcpus``), or None where unknown."""
    try:
        text = open("/sys/devices/system/cpu/isolated").read().strip()
    except OSError:
        return None
    cpus: list[int] = []
    for part in filter(None, text.split(",")):
        lo, _, hi = part.partition("-")
        cpus += range(int(lo), int(hi or lo) + 1)
    return cpus


def spin_throttled(applied: dict) -> bool:
    """Whether a loop busy-waiting every whole step under SCHED_FIFO will be stopped by the kernel:
    with RT throttling on (``sched_rt_runtime_us`` of every ``sched_rt_period_us``; from Linux
    6.12 the fair server) normal tasks that share its CPU get the rest, 50 ms of every second by
    default -- 100 missed 2 kHz deadlines a second: bench_engine.py measured spin under SCHED_FIFO
    on a shared CPU 5408 of 120 000 steps late (lateness p99 39 ms) against 4 with sleep-spin in
    the same run. Not on a CPU the kernel isolated for it, nor with throttling off (runtime -1)."""
    t = applied.get("rt_throttle_us")
    if not (isinstance(applied.get("sched_fifo"), int) and isinstance(t, list) and len(t) == 2):
        return False
    if not 0 <= t[0] < t[1]:
        return False
    return applied.get("cpu") not in (applied.get("isolated_cpus") or [])


def resolve_pacing(opts: RtOptions, applied: dict) -> str:
    """The pacing a loop with ``opts`` uses, given what `apply_rt` could set: ``auto`` busy-waits
    only when the loop really got a CPU of its own (pinned) and the kernel will not throttle it
    for spinning (`spin_throttled`: SCHED_FIFO with RT throttling on)."""
    if opts.pacing != "auto":
        return opts.pacing
    return "spin" if isinstance(applied.get("cpu"), int) and not spin_throttled(applied) else "sleep-spin"


def _thread_usage():
    try:
        import resource

        return resource.getrusage(resource.RUSAGE_THREAD)
    except (ImportError, AttributeError, OSError):   # not Linux
        return None


def _usage_delta(a, b) -> dict | None:
    """Page faults and context switches of the loop thread during the run: a loop that takes
    none is not held up by the kernel on its own account (involuntary switches: preempted)."""
    if a is None or b is None:
        return None
    return {"minor_faults": b.ru_minflt - a.ru_minflt, "major_faults": b.ru_majflt - a.ru_majflt,
            "voluntary_switches": b.ru_nvcsw - a.ru_nvcsw, "involuntary_switches": b.ru_nivcsw - a.ru_nivcsw}


@dataclass
class RunResult:
    state: RunState
    reason: str | None
    trip: Trip | None
    n_samples: int
    indices: dict
    telemetry: dict
    out_dir: Path
    signals: np.ndarray | None = field(default=None, repr=False)
    fail_cause: str | None = None   # a failed run: "loop_died" or "engine_error" (contract section 3)

    def finish_payload(self) -> dict:
        """The body of ``POST /engine/runs/{id}/finish`` (contract section 3)."""
        out = {"state": self.state.value, "reason": self.reason,
               "trip_step": None if self.trip is None else self.trip.step,
               "n_samples": self.n_samples, "indices": self.indices, "telemetry": self.telemetry}
        if self.state is RunState.FAILED:
            out["fail_cause"] = self.fail_cause or "engine_error"
        return out


class RunExecutor:
    """Runs one prepared experiment on a rig.

    Parameters
    ----------
    prep : PreparedRun
        From `rt_engine.core.spec.prepare_run` (params, ground acceleration, limits, mode).
    rig : Rig
    out_dir : path
        Where the spill file and the results go.
    uploader : object, optional
        A `rt_engine.engine.backend_client.RunUploader`; None for a local run.
    ring_rows : int
        Capacity of the sample ring (a power of two).
    rt : RtOptions
    step_hook : callable, optional
        ``hook(k)`` called after every step in the loop thread (tests: inject an e-stop).
    """

    def __init__(self, prep: PreparedRun, rig: Rig, out_dir, uploader=None, ring_rows: int = 1 << 15,
                 rt: RtOptions | None = None, step_hook=None, write_csv: bool = True):
        if ring_rows < 64 or ring_rows & (ring_rows - 1):
            raise ValueError(f"ring_rows: must be a power of two >= 64, got {ring_rows}")
        self.prep, self.rig, self.uploader = prep, rig, uploader
        self.out_dir = Path(out_dir)
        self.rt = rt or RtOptions()
        self.step_hook = step_hook
        self.write_csv = write_csv
        self.state = RunState.PREPARING
        self.estop_reason: str | None = None
        self.estop_source: str | None = None
        self.estop_requested_ns: int | None = None
        self.estop_backend_ns: dict = {}   # the backend's route/push stamps (command channel)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        # the ring is a file: a row in it survives a kill -9 of the engine (loop_process docstring)
        self._shared = SharedBlock(ring_rows, N_CHANNELS, path=self.out_dir / RING_FILE)
        self._ring, self._ctl = self._shared.ring, self._shared.ctl
        self._rows = [self._ring[i] for i in range(ring_rows)]
        self._mask = ring_rows - 1
        self.isolated = self.rt.isolation == "process" and prep.mode == "realtime"
        self.loop_status: str | None = None   # how the loop process ended (isolated runs)
        self._rig_counters: dict | None = None
        self.uploaded = 0      # rows the backend has stored
        self.trip: Trip | None = None
        self.error: str | None = None
        self.loop_died = False
        self.rt_applied: dict = {}
        self.pacing: str | None = None        # the pacing the loop used (realtime runs)
        self.loop_usage: dict | None = None   # page faults, context switches of the loop
        self._loop_done = threading.Event()
        self._writer_done = threading.Event()
        self.upload_errors = 0
        self.upload_gone = False
        self.writer_error: str | None = None
        self.n_steps = prep.n_steps
        self.telemetry = StepTelemetry(prep.n_steps, round(prep.params.dt * 1e9), prep.mode == "realtime")

    # -- shared words: rows published by the loop, rows on the spill file ---------------------
    @property
    def head(self) -> int:
        return int(self._ctl[HEAD])

    @head.setter
    def head(self, v: int) -> None:
        self._ctl[HEAD] = v

    @property
    def tail(self) -> int:
        return int(self._ctl[TAIL])

    @tail.setter
    def tail(self, v: int) -> None:
        self._ctl[TAIL] = v

    # -- control from other threads ---------------------------------------------------------
    def request_estop(self, reason: str = "e-stop", source: str | None = None,
                      backend_stamps: dict | None = None) -> None:
        """Trip the run at the start of the next loop step (from any thread of the engine, or
        from the loop's own hook). ``source`` says who asked (the telemetry's ``estop.source``:
        "command channel", "samples reply", "heartbeat reply", "signal", ...)."""
        if not self._ctl[ESTOP]:
            self.estop_requested_ns = time.monotonic_ns()
            self.estop_reason, self.estop_source = reason, source
            self._ctl[ESTOP] = 1
            self.estop_backend_ns = dict(backend_stamps or {})

    @property
    def progress(self) -> float:
        return min(1.0, self.head / (self.n_steps + 1))

    @property
    def spill_path(self) -> Path:
        return self.out_dir / "samples.f64"

    # -- the loop ------------------------------------------------------------------------------
    def _trip(self, code: str, reason: str, step: int):
        self.trip = Trip(code, reason, step)

    def _prefault(self) -> None:
        """Touch every page the loop will write (ring slots, telemetry arrays) before the first
        deadline: in a forked loop process they are not mapped yet (copy-on-write, or a shared
        file mapping fork did not copy), and each first write would be a page fault inside a step."""
        flat = self._ring.reshape(-1)
        flat[::512] = 0.0   # one float64 per 4 KiB page (page aligned; no row is in the ring yet)
        tel = self.telemetry
        tel.late_ns.fill(0)
        tel.compute_ns.fill(0)
        tel.rtt_ns.fill(-1)

    def _loop(self):
        rig, tel, mon = self.rig, self.telemetry, SafetyMonitor(self.prep.limits)
        rows, mask, cap = self._rows, self._mask, self._mask + 1
        n, ts = self.n_steps, tel.ts_ns
        paced = tel.paced
        spin = int(self.rt.spin_us * 1000)
        hook = self.step_hook
        mono, sleep = time.monotonic_ns, time.sleep
        late_a, comp_a, rtt_a = tel.late_ns, tel.compute_ns, tel.rtt_ns
        self.rt_applied = apply_rt(self.rt) if paced else {}
        self.pacing = resolve_pacing(self.rt, self.rt_applied) if paced else None
        if self.pacing == "spin" and spin_throttled(self.rt_applied):   # asked for explicitly
            run_us, per_us = self.rt_applied["rt_throttle_us"]
            self.rt_applied["warning"] = (f"spin pacing under SCHED_FIFO with RT throttling on, on a CPU not "
                                          f"isolated: the kernel stops this loop up to "
                                          f"{(per_us - run_us) / 1000:g} ms of every {per_us / 1000:g} ms "
                                          f"(sleep-spin, or a core isolated for it: isolcpus)")
        busy = self.pacing == "spin"
        frozen = self.rt.gc_freeze and gc.isenabled()
        usage0 = None
        recorded = 0
        try:
            # the control words as a memoryview: Python ints, half the cost of numpy scalar access
            ctl = memoryview(self._ctl)
            views = [memoryview(r) for r in rows]   # what the monitor reads, made once
            if paced:
                self._prefault()
            rig.initial_row(rows[0])
            ctl[HEAD] = 1
            if frozen:
                gc.collect()
                gc.freeze()
                gc.disable()
            usage0 = _thread_usage()
            t0 = mono() + 2_000_000
            deadline = t0 - ts
            for k in range(1, n + 1):
                if paced:
                    deadline += ts          # t0 + (k-1) Ts
                    if not busy:            # sleep-then-spin: a shared CPU gets the rest of the step
                        wait = deadline - mono()
                        if wait > spin:
                            sleep((wait - spin) * 1e-9)
                    start = mono()
                    while start < deadline:
                        start = mono()
                    late = start - deadline
                else:
                    start = mono()
                    late = 0
                if ctl[ESTOP]:
                    ctl[ESTOP_SEEN_NS], ctl[ESTOP_DEADLINE_NS] = start, deadline if paced else start
                    self._trip("estop", self.estop_reason or "e-stop", k - 1)
                    break
                if k - ctl[TAIL] >= cap:
                    if not paced:          # nothing to keep up with: wait for the writer
                        while k - ctl[TAIL] >= cap and not self._writer_done.is_set():
                            sleep(0.001)
                    if k - ctl[TAIL] >= cap:
                        self._trip("overflow", "sample buffer full: the spill file cannot keep up", k - 1)
                        break
                i = k & mask
                try:
                    rig.step(k, rows[i])
                except RigTrip as exc:
                    if exc.row_written:
                        self._trip(exc.code, exc.reason, k)
                        ctl[HEAD] = k + 1
                    else:
                        self._trip(exc.code, exc.reason, k - 1)
                    break
                tr = mon.check(views[i], k)
                ctl[HEAD] = k + 1       # published: the row is in the ring file before the next command
                late_a[k - 1] = late
                comp_a[k - 1] = mono() - start
                if rig.rtt_ns >= 0:
                    rtt_a[k - 1] = rig.rtt_ns
                recorded = k
                if tr is not None:
                    self.trip = tr
                    break
                if hook is not None:
                    hook(k)
        except Exception as exc:  # an unexpected failure must still end the run safely
            self.error = f"{type(exc).__name__}: {exc}"
        finally:
            tel.n = recorded
            if self.trip is not None or self.error is not None:   # the rig first, the housekeeping after
                try:
                    rig.safe_stop(estop=self.trip is not None and self.trip.code == "estop")
                except Exception:  # noqa: BLE001 - safe_stop must never take the engine down
                    pass
                ctl[SAFE_NS] = getattr(rig, "safe_ns", None) or mono()   # confirmed by the rig, or now
            if usage0 is not None:
                self.loop_usage = _usage_delta(usage0, _thread_usage())
            if frozen:
                gc.enable()
                gc.unfreeze()
            try:
                rig.finish()
            except Exception as exc:  # noqa: BLE001
                self.error = self.error or f"rig finish failed: {exc}"
            self._loop_done.set()

    # -- the loop in its own process ------------------------------------------------------------
    def _loop_outcome(self) -> dict:
        """What the loop process sends back (its memory is its own: trip, error, telemetry...)."""
        tel = self.telemetry
        n = tel.n
        return {"trip": self.trip, "error": self.error, "rt_applied": self.rt_applied,
                "pacing": self.pacing, "loop_usage": self.loop_usage,
                "estop_reason": self.estop_reason, "counters": self.rig.counters(), "n": n,
                "late": tel.late_ns[:n].copy(), "compute": tel.compute_ns[:n].copy(),
                "rtt": tel.rtt_ns[:n].copy()}

    def _loop_isolated(self):
        try:
            out, status = run_forked(self._loop, self._loop_outcome,
                                     on_interrupt=lambda: self.request_estop("engine interrupted (SIGINT)",
                                                                             source="signal"))
            self.loop_status = status
            if out is None:   # the loop process died: whatever it did, make the rig safe
                self.error = f"loop process died ({status})"
                self.loop_died = True
                head = self.head
                try:
                    self.rig.resume_after_loop(self._ring[(head - 1) & self._mask].copy(), head)
                    self.rig.safe_stop()
                    self.rig.finish()
                except Exception:  # noqa: BLE001 - safe_stop must never take the engine down
                    pass
                return
            n, tel = out["n"], self.telemetry
            tel.late_ns[:n], tel.compute_ns[:n], tel.rtt_ns[:n] = out["late"], out["compute"], out["rtt"]
            tel.n = n
            self.trip, self.error, self.rt_applied = out["trip"], out["error"], out["rt_applied"]
            self.pacing, self.loop_usage = out["pacing"], out["loop_usage"]
            self._rig_counters = out["counters"]
            if self.trip is not None and self.trip.code == "estop":   # the reason given by whoever asked
                reason = self.estop_reason or out["estop_reason"]
                if reason:
                    self.trip = dataclasses.replace(self.trip, reason=reason)
        except Exception as exc:  # noqa: BLE001 - fork failed, or the outcome was unreadable
            self.error = self.error or f"loop process: {type(exc).__name__}: {exc}"
        finally:
            self._loop_done.set()

    # -- writer: ring -> spill file -----------------------------------------------------------
    def _writer(self, fd: int):
        cap = self._mask + 1
        try:
            while True:
                done = self._loop_done.is_set()
                head = self.head
                while self.tail < head:
                    a = self.tail & self._mask
                    b = min(head - self.tail, cap - a) + a
                    view = memoryview(self._ring[a:b].tobytes())
                    while view:
                        view = view[os.write(fd, view):]
                    self.tail += b - a
                if done and self.tail >= self.head:
                    return
                self._loop_done.wait(CHUNK_S)
        except OSError as exc:   # disk full, I/O error: the ring fills and the loop trips
            self.writer_error = f"spill file {self.spill_path}: {exc.strerror or exc}"
        finally:
            self._writer_done.set()

    # -- sender: spill file -> backend -------------------------------------------------------
    def _read_rows(self, fd: int, start: int, stop: int) -> bytes:
        return os.pread(fd, (stop - start) * ROW_BYTES, start * ROW_BYTES)

    def upload_pending(self, fd: int, max_rows: int = 4000) -> bool:
        """Upload rows ``[uploaded, tail)`` in chunks; False if the backend did not take them."""
        while self.uploaded < self.tail and not self.upload_gone:
            stop = min(self.tail, self.uploaded + max_rows)
            ans = self.uploader.samples(self.uploaded, self._read_rows(fd, self.uploaded, stop))
            if ans is None:
                self.upload_errors += 1
                return False
            if ans.get("abort"):
                self.request_estop(ans.get("reason") or "aborted by the backend", source="samples reply")
            if ans.get("gone"):
                self.upload_gone = True
                self.uploaded = self.tail
                return True
            stored = ans.get("stored_until")
            new = int(stored) if isinstance(stored, int) and not isinstance(stored, bool) else stop
            if new <= self.uploaded:   # not taken, or the backend wants earlier rows again
                self.uploaded = max(0, new)
                self.upload_errors += 1
                return False
            self.uploaded = min(new, self.tail)
        return True

    def _sender(self, fd: int):
        up = self.uploader
        next_hb = 0.0
        while True:
            writer_done = self._writer_done.is_set()
            ok = self.upload_pending(fd)
            now = time.monotonic()
            if now >= next_hb:
                ans = up.heartbeat(self.progress, max(0, self.head - 1))
                if ans is not None and ans.get("abort"):
                    self.request_estop(ans.get("reason") or "aborted by the backend",
                                       source="heartbeat reply")
                next_hb = now + up.heartbeat_s
            if writer_done and (self.upload_gone or (ok and self.uploaded >= self.tail)):
                return
            if writer_done and not up.keep_trying():
                return
            time.sleep(CHUNK_S if ok else up.backoff_s())

    # -- the whole run -------------------------------------------------------------------------
    def _keep_off_the_loop_cpu(self) -> set | None:
        """A loop process pinned to a CPU gets that CPU to itself as far as this engine goes: the
        writer and sender threads (started from this thread, which also forks the loop) inherit
        an affinity without it. On a kernel without preemption a thread in a long system call
        (the writer's write, the sender's socket) holds its CPU until it returns. Returns the
        thread's previous affinity to restore, or None if nothing changed."""
        if not (self.isolated and self.prep.mode == "realtime" and self.rt.cpu is not None):
            return None
        try:
            prev = os.sched_getaffinity(0)
            others = prev - {int(self.rt.cpu)}
            if not others or others == prev:
                return None
            os.sched_setaffinity(0, others)
            return prev
        except (OSError, AttributeError, ValueError):
            return None

    def run(self) -> RunResult:
        """Execute the run to its end; never raises for rig, limit or backend trouble."""
        self.out_dir.mkdir(parents=True, exist_ok=True)
        try:
            self.rig.prepare(RigSetup(self.prep.params, self.prep.ag, self.n_steps, self.prep.limits))
        except Exception as exc:  # noqa: BLE001 - reported as a failed run
            return self._final(RunState.FAILED, f"rig {self.rig.name} not ready: {exc}")
        if self.uploader is not None:
            try:
                self.uploader.start(self.prep.snapshot, self.n_steps, list(CHANNEL_NAMES))
            except Exception:
                self.rig.finish()   # disarm the rig: the run never started
                self._shared.remove()
                raise
        fd = os.open(self.spill_path, os.O_CREAT | os.O_TRUNC | os.O_WRONLY, 0o644)
        rfd = os.open(self.spill_path, os.O_RDONLY)
        switch = sys.getswitchinterval()
        if self.prep.mode == "realtime" and not self.isolated:   # GIL back within ~switch_s of asking
            sys.setswitchinterval(self.rt.switch_s)
        affinity = self._keep_off_the_loop_cpu()
        try:
            self.state = RunState.RUNNING
            writer = threading.Thread(target=self._writer, args=(fd,), name="rt-writer", daemon=True)
            threads = [writer]
            if not self.isolated:
                threads.append(threading.Thread(target=self._loop, name="rt-loop", daemon=True))
            if self.uploader is not None:
                threads.append(threading.Thread(target=self._sender, args=(rfd,), name="rt-sender",
                                                daemon=True))
            for t in threads:
                t.start()
            if self.isolated:   # this thread waits for the loop process (it holds no lock meanwhile)
                self._loop_isolated()
            for t in threads:
                t.join()
        finally:
            sys.setswitchinterval(switch)
            if affinity is not None:
                os.sched_setaffinity(0, affinity)
            os.close(fd)
        try:
            if self.writer_error is not None:
                state, reason = RunState.FAILED, self.writer_error
            elif self.error is not None:
                state, reason = RunState.FAILED, self.error
            elif self.trip is not None:
                state, reason = RunState.ABORTED, f"{self.trip.reason} (step {self.trip.step})"
            else:
                state, reason = RunState.COMPLETED, None
            return self._final(state, reason, rfd)
        finally:
            os.close(rfd)

    def _final(self, state: RunState, reason: str | None, rfd: int | None = None) -> RunResult:
        n = self.tail
        if n >= self.head:   # every published row is on the spill file (else keep the ring for a resume)
            self._shared.remove()
        if rfd is not None and n:
            sig = np.frombuffer(self._read_rows(rfd, 0, n), dtype="<f8").reshape(n, N_CHANNELS)
        else:
            sig = np.zeros((0, N_CHANNELS))
        indices = {}
        if n >= 2:
            try:
                indices = self.prep.indices(sig)
            except Exception as exc:  # noqa: BLE001 - indices must not lose the run
                indices = {"error": f"{type(exc).__name__}: {exc}"}
        tel = self.telemetry.summary(self.prep.params.dt)
        tel.update(rig=self.rig.name, rig_kind=self.rig.kind, mode=self.prep.mode, rt=self.rt_applied,
                   counters=self._rig_counters if self._rig_counters is not None else self.rig.counters(),
                   upload_errors=self.upload_errors, isolation="process" if self.isolated else "thread",
                   pacing=self.pacing or "none (fast)")
        if self.loop_usage is not None:
            tel["loop_usage"] = self.loop_usage
        if self.rig.hardware:   # how long the rig may stay silent before the run trips (on screen)
            steps = int(self.prep.limits.timeout_steps)
            tel.update(measurement_timeout_steps=steps,
                       measurement_timeout_ms=round(steps * self.prep.params.dt * 1e3, 6))
        if self.loop_status is not None:
            tel["loop_process"] = self.loop_status
        if self.trip is not None and self.trip.code == "estop":
            tel["estop"] = self._estop_telemetry()
        self.state = state
        cause = None
        if state is RunState.FAILED:
            cause = "loop_died" if self.loop_died and reason == self.error else "engine_error"
        res = RunResult(state, reason, self.trip, n, indices, tel, self.out_dir, sig, cause)
        self._write_results(res)
        if self.uploader is None and self.spill_path.exists():
            self.spill_path.unlink()   # a local run's record is signals.npy
        return res

    def _estop_telemetry(self) -> dict:
        """When the e-stop was asked for, seen by the loop, and the rig made safe (monotonic ns,
        one clock for the whole machine: a caller can set its own timestamps beside them)."""
        ctl, ts = self._ctl, self.telemetry.ts_ns
        seen, safe = int(ctl[ESTOP_SEEN_NS]), int(ctl[SAFE_NS])
        out = {"source": self.estop_source, "requested_mono_ns": self.estop_requested_ns,
               "seen_mono_ns": seen or None, "seen_deadline_mono_ns": int(ctl[ESTOP_DEADLINE_NS]) or None,
               "safe_mono_ns": safe or None, "seen_step": self.trip.step + 1, "ts_ns": ts}
        if seen and self.estop_requested_ns:
            out["request_to_seen_ms"] = (seen - self.estop_requested_ns) / 1e6
        b = self.estop_backend_ns
        if "route_ns" in b:
            out["backend_route_mono_ns"] = b["route_ns"]
        if "pushed_ns" in b:
            out["backend_pushed_mono_ns"] = b["pushed_ns"]
            if self.estop_requested_ns:
                out["pushed_to_heard_ms"] = (self.estop_requested_ns - b["pushed_ns"]) / 1e6
        if seen and safe:
            out["seen_to_safe_steps"] = (safe - seen) / ts
        return out

    def _write_results(self, res: RunResult):
        d = self.out_dir
        np.save(d / "signals.npy", res.signals)
        if self.write_csv:
            np.savetxt(d / "signals.csv", res.signals, delimiter=",", header=csv_header(), comments="",
                       fmt="%.10g")
        final_row = (dict(zip(CHANNEL_NAMES, map(float, res.signals[-1]), strict=True))
                     if res.n_samples else None)
        doc = {"state": res.state.value, "reason": res.reason, "trip": None if res.trip is None else
               res.trip.to_dict(), "n_samples": res.n_samples, "n_steps": self.n_steps,
               "final_state": final_row, "spec": self.prep.spec, "limits": self.prep.limits.to_dict()}
        (d / "result.json").write_text(json.dumps(doc, indent=2, default=_jsonable))
        (d / "indices.json").write_text(json.dumps(res.indices, indent=2, default=_jsonable))
        (d / "telemetry.json").write_text(json.dumps(res.telemetry, indent=2, default=_jsonable))
        (d / "snapshot.json").write_text(json.dumps(self.prep.snapshot, default=_jsonable))


def _jsonable(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, float) and not math.isfinite(o):
        return None
    return str(o)
