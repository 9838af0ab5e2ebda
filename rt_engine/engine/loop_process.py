"""Running a paced loop in a process of its own, sharing its sample ring with the parent.

Why a process: in one CPython process every thread shares one interpreter lock. A paced loop that
wakes for its deadline while the spill writer or the backend sender holds the lock waits for it
(up to the switch interval), and the bench showed that as lateness the bare loop does not have.
A forked child holds its own interpreter: the loop never waits for the parent's threads, and the
parent's writer and sender read the ring from shared memory as before.

What is shared (one ``MAP_SHARED`` mapping made before the fork): the sample ring and a small
control block of int64 words: ``HEAD`` (rows published by the loop), ``TAIL`` (rows the writer has
put on the spill file; the loop's overflow check reads it) and ``ESTOP`` (set by the parent or the
loop's own hook; the loop checks it every step). When the loop trips on ``ESTOP`` it stamps
``ESTOP_SEEN_NS`` (``time.monotonic_ns``, one clock for every process of the machine) and
``ESTOP_DEADLINE_NS`` (that step's deadline), and on a trip ``SAFE_NS`` (when the rig confirmed its
safe state, else when ``safe_stop`` returned): the e-stop latency telemetry. Everything else the
loop produces (trip, error, timing telemetry, the rig's counters) comes back once, pickled through
a pipe, after the loop ended.

The mapping is a file (``SharedBlock(..., path=run_dir / RING_FILE)``): a row the loop writes
into its ring slot is in the kernel's page cache of that file at once, and the kernel keeps (and
writes back) a file's pages whatever becomes of the processes that mapped it -- a kill -9 of the
engine loses no row the loop had published, and the loop publishes row k before it sends step
k+1's command to the rig. `rt_engine.engine.spill_resume.recover_ring` appends the rows the writer
had not copied yet to the spill file after such a death. Layout of the file: the ring
(``rows x width`` little-endian float64, row k in slot ``k % rows``), then 10 int64 control words
(``HEAD``, ``TAIL``, ``ESTOP``, magic ``RING_MAGIC``, ``rows``, ``width``, ``ESTOP_SEEN_NS``,
``ESTOP_DEADLINE_NS``, ``SAFE_NS``, one spare).

The child dies with its parent (``PR_SET_PDEATHSIG`` = SIGKILL): a killed engine never leaves a
loop driving a rig; a hardware rig's own watchdog then takes it to its safe state.
"""

from __future__ import annotations

import ctypes
import mmap
import os
import pickle
import signal
import socket
import stat
import sys

import numpy as np

__all__ = ["SharedBlock", "read_ring_file", "run_forked", "HEAD", "TAIL", "ESTOP", "ESTOP_SEEN_NS",
           "ESTOP_DEADLINE_NS", "SAFE_NS", "RING_FILE", "RING_MAGIC", "describe_status"]

HEAD, TAIL, ESTOP = 0, 1, 2
_MAGIC, _ROWS, _WIDTH = 3, 4, 5
ESTOP_SEEN_NS, ESTOP_DEADLINE_NS, SAFE_NS = 6, 7, 8   # the e-stop latency telemetry
_CTL_WORDS = 10
RING_FILE = "samples.ring"
RING_MAGIC = 0x32474E4952544651   # b"QFTRING2" little-endian (10 control words; "QFTRING1" had 8)
_PR_SET_PDEATHSIG = 1


class SharedBlock:
    """A sample ring of ``rows x width`` float64 and the control words, in memory a forked child
    shares with its parent (private memory works the same for a loop thread).

    ``path``: map this file (created or truncated; its blocks reserved so that a full disk is an
    error here rather than a SIGBUS in the loop, and every page touched so that the loop takes no
    page fault on its first pass); None: anonymous memory.
    """

    def __init__(self, rows: int, width: int, path=None):
        ring_bytes = rows * width * 8
        size = ring_bytes + _CTL_WORDS * 8
        self.path = path
        if path is None:
            self._map = mmap.mmap(-1, size)   # anonymous => MAP_SHARED
        else:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_TRUNC, 0o644)
            try:
                os.posix_fallocate(fd, 0, size)
                self._map = mmap.mmap(fd, size, mmap.MAP_SHARED, mmap.PROT_READ | mmap.PROT_WRITE)
            finally:
                os.close(fd)
        self.ring = np.frombuffer(self._map, dtype=np.float64, count=rows * width).reshape(rows, width)
        self.ctl = np.frombuffer(self._map, dtype=np.int64, count=_CTL_WORDS, offset=ring_bytes)
        self.ring.fill(0.0)
        self.ctl[:] = 0
        self.ctl[_MAGIC], self.ctl[_ROWS], self.ctl[_WIDTH] = RING_MAGIC, rows, width

    def remove(self) -> None:
        """Delete the file (its rows are all on the spill file); the mapping stays usable."""
        if self.path is not None:
            try:
                os.unlink(self.path)
            except FileNotFoundError:
                pass


def read_ring_file(path) -> tuple[np.ndarray, int, int] | None:
    """``(ring, head, tail)`` of a ring file a dead engine left (a copy), or None if ``path`` is
    not one (missing, short, another layout)."""
    try:
        raw = np.fromfile(path, dtype="<i8")
    except (OSError, ValueError):
        return None
    if raw.size < _CTL_WORDS:
        return None
    ctl = raw[-_CTL_WORDS:]
    rows, width = int(ctl[_ROWS]), int(ctl[_WIDTH])
    if ctl[_MAGIC] != RING_MAGIC or rows <= 0 or width <= 0 or raw.size != rows * width + _CTL_WORDS:
        return None
    ring = raw[: rows * width].view("<f8").reshape(rows, width)
    return ring, int(ctl[HEAD]), int(ctl[TAIL])


def _die_with_parent(parent: int) -> None:
    if sys.platform.startswith("linux"):
        try:
            ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent:   # the parent died before prctl took effect
        os._exit(1)


def _close_listeners() -> None:
    """Close the listening sockets the child inherited (a server of the parent's, e.g. a test's
    fake backend): the loop never accepts, and holding them would keep their ports busy after the
    parent closes them. Connected sockets (the rig's) stay."""
    try:
        fds = [int(n) for n in os.listdir("/proc/self/fd")]
    except OSError:
        return
    for fd in fds:
        if fd < 3:
            continue
        try:
            if not stat.S_ISSOCK(os.fstat(fd).st_mode):
                continue
            s = socket.socket(fileno=fd)
            try:
                listening = s.getsockopt(socket.SOL_SOCKET, socket.SO_ACCEPTCONN)
            finally:
                s.detach()
            if listening:
                os.close(fd)
        except OSError:
            pass


def describe_status(status: int) -> str:
    """A waitpid status in words ("killed by signal 9", "exit code 1")."""
    if os.WIFSIGNALED(status):
        sig = os.WTERMSIG(status)
        try:
            name = signal.Signals(sig).name
        except ValueError:
            name = str(sig)
        return f"killed by signal {sig} ({name})"
    return f"exit code {os.waitstatus_to_exitcode(status)}"


def run_forked(loop, collect, on_interrupt=None):
    """Run ``loop()`` in a forked child; return ``(result, status_text)``.

    ``collect()`` is called in the child after ``loop`` and must return something picklable: that
    is the parent's ``result``. If the child dies before sending all of it, ``result`` is None and
    ``status_text`` says how it ended. SIGINT is ignored in the child: a SIGINT in the parent calls
    ``on_interrupt()`` (which e-stops the loop through the shared block) and the parent goes on
    waiting for the child, so the run still ends with its samples and reason.
    """
    parent = os.getpid()
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:   # the child: the loop, the result, and out -- no atexit, no buffers flushed
        code = 0
        try:
            os.close(r)
            signal.signal(signal.SIGINT, signal.SIG_IGN)
            _die_with_parent(parent)
            _close_listeners()
            loop()
            view = memoryview(pickle.dumps(collect(), protocol=pickle.HIGHEST_PROTOCOL))
            while view:
                view = view[os.write(w, view):]
        except BaseException:  # noqa: BLE001 - the parent reports a child without a result
            code = 70
        finally:
            os._exit(code)
    os.close(w)
    chunks = []
    try:
        while True:
            try:
                b = os.read(r, 1 << 20)
            except KeyboardInterrupt:
                if on_interrupt is not None:
                    on_interrupt()
                continue
            if not b:
                break
            chunks.append(b)
    finally:
        os.close(r)
    while True:
        try:
            _, status = os.waitpid(pid, 0)
            break
        except KeyboardInterrupt:
            if on_interrupt is not None:
                on_interrupt()
    try:
        result = pickle.loads(b"".join(chunks)) if chunks else None
    except (pickle.UnpicklingError, EOFError, ValueError):   # the child died while sending
        result = None
    return result, describe_status(status)
