"""Real processes in tests: free ports, waiting on a condition, and child processes that are read
by a thread (a full pipe never blocks them), stopped with a timeout, and killed with the test.

One copy for every test directory (engine, e2e, backend, browser); benchmarks/ keep their own
(they run as scripts and import nothing from tests/).
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import httpx

from qftlab.proc import die_with_parent

__all__ = ["QFTLAB", "ROOT", "Proc", "free_port", "stop_all", "wait_for"]

ROOT = Path(__file__).resolve().parents[2]
QFTLAB = [sys.executable, "-m", "qftlab"]


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    """A port on 127.0.0.1 that nothing listens on now (TCP by default, ``socket.SOCK_DGRAM`` for UDP)."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(cond: Callable, timeout: float, what, interval: float = 0.1):
    """Call ``cond`` until it returns something true and return that; an HTTP or OS error counts
    as not yet. Past ``timeout`` s fail, naming ``what`` (a string, or a callable giving one, for a
    message that shows the state at the time) and the last value or error seen."""
    end = time.monotonic() + timeout
    last = None
    while True:
        try:
            last = cond()
            if last:
                return last
        except (httpx.HTTPError, OSError) as exc:
            last = exc
        if time.monotonic() > end:
            raise AssertionError(f"timed out after {timeout:.0f} s waiting for "
                                 f"{what() if callable(what) else what} (last: {last!r})")
        time.sleep(interval)


class Proc:
    """A child process that dies with the test process (``PR_SET_PDEATHSIG``), its output drained
    into ``lines`` by a thread: stdout and stderr together, or stderr into ``err_lines`` when
    ``stderr_apart``. ``log``: an open text file that gets every line as well.
    ``new_session``: its own process group (a Ctrl-C in the terminal reaches only pytest, whose
    teardown stops the child)."""

    def __init__(self, argv: list[str], *, env: dict | None = None, cwd: Path | str = ROOT,
                 stdin: bool = False, stderr_apart: bool = False, log=None, new_session: bool = False):
        self.p = subprocess.Popen(argv, cwd=cwd, env=env, stdin=subprocess.PIPE if stdin else None,
                                  stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE if stderr_apart else subprocess.STDOUT,
                                  text=True, errors="replace", preexec_fn=die_with_parent,
                                  start_new_session=new_session)
        self.lines: list[str] = []
        self.err_lines: list[str] = []
        self._log = log
        self._drains = [self._drain(self.p.stdout, self.lines)]
        if stderr_apart:
            self._drains.append(self._drain(self.p.stderr, self.err_lines))

    def _drain(self, pipe, into: list[str]) -> threading.Thread:
        def run():
            try:
                for line in pipe:
                    into.append(line)
                    if self._log is not None:
                        self._log.write(line)
                        self._log.flush()
            except (ValueError, OSError):   # the pipe or the log closed under it by stop()
                pass

        t = threading.Thread(target=run, daemon=True)
        t.start()
        return t

    @property
    def pid(self) -> int:
        return self.p.pid

    @property
    def returncode(self) -> int | None:
        return self.p.returncode

    def poll(self) -> int | None:
        return self.p.poll()

    def send_signal(self, sig: int) -> None:
        self.p.send_signal(sig)

    def write(self, text: str) -> None:
        """Write to its stdin (``stdin=True``) and flush."""
        self.p.stdin.write(text)
        self.p.stdin.flush()

    def text(self) -> str:
        return "".join(self.lines)

    def err_text(self) -> str:
        return "".join(self.err_lines)

    def wait_line(self, match: str | Callable[[str], bool], timeout: float) -> str:
        """The first output line containing ``match`` (or for which ``match(line)`` is true), waiting
        up to ``timeout`` s; fails at once, with the output, if the process ends without one."""
        pred = match if callable(match) else (lambda line: match in line)
        end = time.monotonic() + timeout
        while True:
            exited = self.p.poll() is not None
            if exited:   # the rest of its output may still be in the pipe
                self._join(1.0)
            for line in list(self.lines):
                if pred(line):
                    return line
            if exited or time.monotonic() > end:
                how = f"exited {self.p.returncode}" if exited else f"not within {timeout:.0f} s"
                raise AssertionError(f"no line {match!r} from {self.p.args[:5]} ({how}); output:\n"
                                     f"{self.text()[-3000:]}{self.err_text()[-2000:]}")
            time.sleep(0.05)

    def wait(self, timeout: float) -> int:
        """Wait for it to exit (``subprocess.TimeoutExpired`` past ``timeout``); its output is then
        complete in ``lines``/``err_lines``."""
        rc = self.p.wait(timeout)
        self._join(5.0)
        return rc

    def _join(self, timeout: float) -> None:
        # children that inherited the pipe may hold it open after this process ended: bounded
        for t in self._drains:
            t.join(timeout)

    def terminate(self) -> None:
        """SIGTERM if still running (and SIGCONT first: a frozen process cannot handle SIGTERM)."""
        if self.p.poll() is None:
            try:
                os.kill(self.p.pid, signal.SIGCONT)
                self.p.terminate()
            except ProcessLookupError:
                pass

    def stop(self, timeout: float = 20.0) -> int:
        """SIGTERM, wait up to ``timeout`` s, then SIGKILL; reaped, pipes closed. Returns its exit code."""
        self.terminate()
        try:
            self.p.wait(timeout)
        except subprocess.TimeoutExpired:
            self.p.kill()
            self.p.wait()
        self._join(5.0)
        for f in (self.p.stdin, self.p.stdout, self.p.stderr):
            if f is not None:
                try:
                    f.close()
                except OSError:
                    pass
        return self.p.returncode


def stop_all(procs, timeout: float = 20.0) -> None:
    """Stop every process (``None`` entries skipped): SIGTERM to all first, so they shut down
    together, then each is waited for (``timeout`` s, then SIGKILL)."""
    procs = [p for p in procs if p is not None]
    for p in procs:
        p.terminate()
    for p in procs:
        p.stop(timeout)
