"""``qftlab serve``'s children (the engine, the rig emulator), kept running: a child that dies is
restarted with exponential backoff, and each child's state goes to a small JSON status file that
the backend's ``/health`` reports (``Settings.COMPONENTS_FILE``; docs/backend.md, "Health").

States: ``starting`` (spawned, its ready line not printed yet), ``running`` (ready line seen),
``restarting`` (died; waiting out its backoff), ``stopped`` (serve is stopping). A child's output
is forwarded line by line to serve's stdout as before; its ready line (``engine registered as``,
``rig-emulator listening on``) makes it ``running``.

The status file (written atomically on every change and at least every second)::

    {"format": 1, "supervisor_pid": 123, "updated_at": <unix s>, "updated_mono": <CLOCK_MONOTONIC s>,
     "components": {"engine": {"state": "running", "pid": 456, "restarts": 1,
                               "last_exit": "killed by signal 9 (SIGKILL)", "since": <unix s>}, ...}}

The children die with serve (``PR_SET_PDEATHSIG``, which follows the thread that spawned them:
every spawn happens in the supervisor's own thread, which lives as long as serve).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from qftlab.proc import die_with_parent

__all__ = ["Child", "Supervisor", "STATUS_FORMAT"]

STATUS_FORMAT = 1


def _exit_text(code: int) -> str:
    if code < 0:
        import signal

        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = str(-code)
        return f"killed by signal {-code} ({name})"
    return f"exit code {code}"


@dataclass
class Child:
    """One supervised process: its name, command line and ready line."""

    name: str
    argv: list[str]
    ready: str
    proc: subprocess.Popen | None = field(default=None, repr=False)
    state: str = "starting"
    restarts: int = 0
    last_exit: str | None = None
    since: float = 0.0            # unix time of the last state change
    started_mono: float = 0.0
    next_start: float = 0.0       # monotonic time of the next spawn while restarting
    backoff_s: float = 0.0

    def status(self) -> dict:
        d = {"state": self.state, "pid": self.proc.pid if self.proc is not None and self.state != "restarting"
             else None, "restarts": self.restarts, "last_exit": self.last_exit, "since": self.since}
        if self.state == "restarting":
            d["restart_in_s"] = round(max(0.0, self.next_start - time.monotonic()), 2)
        return d


class Supervisor:
    """Start the children, restart any that dies, write the status file.

    Parameters
    ----------
    children : list of Child
    status_path : Path
        The JSON status file (see the module docstring).
    min_backoff_s, max_backoff_s : float
        First restart delay, doubled for each death within ``stable_s`` of the last start.
    stable_s : float
        A child running this long has its backoff reset.
    """

    def __init__(self, children: list[Child], status_path: Path, min_backoff_s: float = 0.5,
                 max_backoff_s: float = 30.0, stable_s: float = 30.0, env: dict | None = None):
        self.children = children
        self.status_path = Path(status_path)
        self.min_backoff_s, self.max_backoff_s, self.stable_s = min_backoff_s, max_backoff_s, stable_s
        self.env = env
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._changed = True
        self._thread: threading.Thread | None = None
        self.write_status()

    # -- the supervisor thread ---------------------------------------------------------------
    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="serve-supervisor", daemon=True)
        self._thread.start()

    def _set(self, c: Child, state: str) -> None:
        with self._lock:
            c.state, c.since = state, time.time()
            self._changed = True

    def _spawn(self, c: Child) -> None:
        c.proc = subprocess.Popen(c.argv, stdout=subprocess.PIPE, stderr=None, text=True, bufsize=1,
                                  env=self.env, preexec_fn=die_with_parent)
        c.started_mono = time.monotonic()
        self._set(c, "starting")
        threading.Thread(target=self._forward, args=(c, c.proc), name=f"serve-out-{c.name}",
                         daemon=True).start()

    def _forward(self, c: Child, proc: subprocess.Popen) -> None:
        """Copy the child's stdout to ours; its ready line makes it ``running``."""
        for line in proc.stdout:
            sys.stdout.write(line)
            sys.stdout.flush()
            if c.ready in line and c.proc is proc and c.state == "starting":
                self._set(c, "running")
        proc.stdout.close()

    def _run(self) -> None:
        for c in self.children:
            self._spawn(c)
        last_write = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            for c in self.children:
                if c.state in ("starting", "running") and c.proc.poll() is not None:
                    code = c.proc.returncode
                    lived = now - c.started_mono
                    c.backoff_s = (self.min_backoff_s if lived >= self.stable_s or not c.backoff_s
                                   else min(self.max_backoff_s, c.backoff_s * 2))
                    c.next_start = now + c.backoff_s
                    c.last_exit = _exit_text(code)
                    self._set(c, "restarting")
                    print(f"qftlab serve: {c.name} {c.last_exit}; restarting in {c.backoff_s:g} s",
                          flush=True)
                elif c.state == "restarting" and now >= c.next_start:
                    c.restarts += 1
                    self._spawn(c)
            if self._changed or now - last_write >= 1.0:
                self.write_status()
                last_write = now
            self._stop.wait(0.1)

    # -- status ------------------------------------------------------------------------------
    def snapshot(self) -> dict:
        with self._lock:
            self._changed = False
            return {"format": STATUS_FORMAT, "supervisor_pid": os.getpid(), "updated_at": time.time(),
                    "updated_mono": time.monotonic(),
                    "components": {c.name: c.status() for c in self.children}}

    def write_status(self) -> None:
        doc = self.snapshot()
        tmp = self.status_path.with_name(self.status_path.name + ".tmp")
        try:
            self.status_path.parent.mkdir(parents=True, exist_ok=True)
            tmp.write_text(json.dumps(doc))
            os.replace(tmp, self.status_path)
        except OSError as exc:   # the health route then reports the file as stale: say why here
            sys.stderr.write(f"qftlab serve: cannot write {self.status_path}: {exc.strerror or exc}\n")

    # -- stopping ----------------------------------------------------------------------------
    def stop(self, timeout_s: float = 8.0) -> None:
        """No more restarts; SIGTERM every child, SIGKILL after ``timeout_s``."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        procs = [c.proc for c in self.children if c.proc is not None]
        for p in procs:
            if p.poll() is None:
                p.terminate()
        deadline = time.monotonic() + timeout_s
        for p in procs:
            try:
                p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        for c in self.children:
            self._set(c, "stopped")
        self.write_status()
