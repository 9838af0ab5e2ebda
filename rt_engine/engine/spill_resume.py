"""Resume unfinished uploads after an engine restart.

A backend-driven run writes every sample row to its spill file ``<work-dir>/run-<id>/samples.f64``
(raw little-endian float64 rows of ``N_CHANNELS``, the bytes of the samples API) and the sender
uploads from it. If the engine process dies (kill -9, power cut of the engine PC only, OOM), the
rows on the spill file that the backend had not stored yet would be lost; the backend's heartbeat
watchdog marks the run ``failed`` ("engine heartbeat lost") keeping what it got.

Before each run ``qftlab engine`` writes a small sidecar ``run-<id>/upload.json`` (run id,
engine id, backend, row layout) and removes it once every row is stored. At start (after
registering) it calls `resume_at_startup`, which, for every sidecar left in the work dir:

1. skips it if it belongs to another backend or engine (left for them);
2. asks the backend where the run's stored rows end (an empty samples chunk with ``resume=true``
   and ``engine_id``). A run that still looks alive (``running``: its heartbeat timeout has not
   expired yet) answers 409 "still running" and is retried later, in a background thread that
   waits while a run is executing; a run that is final for any other reason than the heartbeat
   watchdog (or someone else's run) refuses (the sidecar becomes ``upload.refused.json`` with the
   reason, the spill file is kept for a person);
3. uploads the missing rows ``[stored_until, rows in the spill file)`` in chunks, idempotent by
   ``start`` as always; the backend keeps the run ``failed`` and records how many rows were
   recovered (reason, telemetry ``recovered_samples``, audit ``run.samples_recovered``);
4. when everything is stored, removes the sidecar and the spill file (as a run that ended
   normally does).

Rows the loop had published but the writer had not yet copied to the spill file are not lost:
the loop's ring is a memory-mapped file next to it (``samples.ring``, `rt_engine.engine.loop_process`),
and `recover_ring` (step 0 of every resume) appends them to the spill file -- after a torn last
row (the process died inside a write) is cut off -- and removes the ring file. So every step
whose command reached the rig has its rows uploaded, but for the one step in flight.
"""

from __future__ import annotations

import json
import os
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rt_engine.core.channels import N_CHANNELS
from rt_engine.engine.loop_process import RING_FILE, read_ring_file

__all__ = ["SIDECAR", "REFUSED", "SPILL", "ResumeResult", "recover_ring", "write_sidecar", "remove_sidecar",
           "find_sidecars", "resume_one", "resume_all", "resume_at_startup"]

SIDECAR = "upload.json"
REFUSED = "upload.refused.json"
SPILL = "samples.f64"
ROW_BYTES = N_CHANNELS * 8
CHUNK_ROWS = 4000
FORMAT = 1


@dataclass
class ResumeResult:
    """What became of one sidecar. ``state``: ``done`` (every row stored, sidecar and spill
    removed), ``pending`` (run still running on the backend: retry later), ``unavailable``
    (backend away: retry later), ``refused`` (the backend will not take them: sidecar renamed),
    ``skipped`` (another backend's or engine's), ``stalled`` (the backend stopped advancing;
    sidecar kept)."""

    run_id: int | None
    state: str
    rows: int = 0            # whole rows in the spill file
    stored_before: int = 0   # the backend's stored_until before the resume
    stored_after: int = 0
    detail: str = ""
    from_ring: int = 0       # rows the dead engine's ring file added to the spill file

    @property
    def sent(self) -> int:
        return max(0, self.stored_after - self.stored_before)

    @property
    def retry(self) -> bool:
        return self.state in ("pending", "unavailable", "stalled")

    def line(self) -> str:
        head = f"spill resume: run {self.run_id}: "
        if self.state == "done":
            return head + (f"{self.sent} samples recovered from the spill file "
                           f"(stored {self.stored_after} of {self.rows}; "
                           f"{self.from_ring} of them from its ring)")
        return head + f"{self.state}" + (f": {self.detail}" if self.detail else "")


def write_sidecar(run_dir: Path, run_id: int, engine_id: int, backend: str) -> Path:
    """Write ``run_dir/upload.json`` atomically (before the run's spill file exists)."""
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    doc = {"format": FORMAT, "run_id": int(run_id), "engine_id": int(engine_id), "backend": backend,
           "spill": SPILL, "n_channels": N_CHANNELS, "row_bytes": ROW_BYTES, "dtype": "<f8",
           "pid": os.getpid(), "created": time.time()}
    path = run_dir / SIDECAR
    tmp = run_dir / (SIDECAR + ".tmp")
    tmp.write_text(json.dumps(doc, indent=1))
    os.replace(tmp, path)
    return path


def remove_sidecar(run_dir: Path) -> None:
    """The upload is complete: forget it."""
    try:
        (Path(run_dir) / SIDECAR).unlink()
    except FileNotFoundError:
        pass


def find_sidecars(work_dir: Path) -> list[Path]:
    """Every ``run-*/upload.json`` under ``work_dir``, oldest run id first."""
    work = Path(work_dir)
    if not work.is_dir():
        return []

    def key(p: Path):
        tail = p.parent.name.removeprefix("run-")
        return (0, int(tail), "") if tail.isdigit() else (1, 0, tail)

    return sorted(work.glob(f"run-*/{SIDECAR}"), key=key)


def _refuse(sidecar: Path, doc: dict, detail: str) -> None:
    """Keep the spill file for a person; rename the sidecar so the next start does not retry."""
    doc = dict(doc, refused=detail, refused_at=time.time())
    try:
        (sidecar.parent / REFUSED).write_text(json.dumps(doc, indent=1))
        sidecar.unlink()
    except OSError:
        pass


def _post(client, run_id: int, engine_id: int, start: int, data: bytes) -> dict:
    return client.call("POST", f"/runs/{run_id}/samples", content=data, retries=1,
                       params={"start": start, "engine_id": engine_id, "resume": "true"}) or {}


def recover_ring(run_dir: Path, spill_name: str = SPILL) -> int:
    """Append to ``run_dir``'s spill file the rows a dead engine's ring file holds beyond it, and
    remove the ring file; returns the rows appended (0 without a ring file). A torn last row of
    the spill file is cut off first. Raises `OSError` for the disk (ring file kept)."""
    run_dir = Path(run_dir)
    ring_path = run_dir / RING_FILE
    got = read_ring_file(ring_path)
    if got is None:
        if ring_path.exists():   # not a ring of ours (or truncated): leave it to a person
            sys.stderr.write(f"qftlab engine: {ring_path}: not a sample ring, left alone\n")
        return 0
    ring, head, _ = got
    rows = ring.shape[0]
    if ring.shape[1] != N_CHANNELS:
        sys.stderr.write(f"qftlab engine: {ring_path}: rows of {ring.shape[1]} channels, left alone\n")
        return 0
    fd = os.open(run_dir / spill_name, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        n = os.fstat(fd).st_size // ROW_BYTES
        os.ftruncate(fd, n * ROW_BYTES)
        added = 0
        # the loop never overwrites a slot the writer has not copied (overflow trip), so rows
        # [n, head) are all still in the ring; a spill longer than head (cannot happen) adds none
        if head > n >= head - rows:
            view = memoryview(ring[np.arange(n, head) % rows].tobytes())
            off = n * ROW_BYTES
            while view:
                k = os.pwrite(fd, view, off)
                view, off = view[k:], off + k
            added = head - n
        elif head > n:
            sys.stderr.write(f"qftlab engine: {ring_path}: rows {n}..{head} no longer in the ring\n")
        os.fsync(fd)
    finally:
        os.close(fd)
    ring_path.unlink()
    return added


def resume_one(client, engine_id: int, sidecar: Path, chunk_rows: int = CHUNK_ROWS) -> ResumeResult:
    """Upload the rows of one sidecar's spill file the backend is missing (see the module doc)."""
    from rt_engine.engine.backend_client import BackendError, BackendUnavailable

    sidecar = Path(sidecar)
    try:
        doc = json.loads(sidecar.read_text())
        run_id = int(doc["run_id"])
        owner = int(doc["engine_id"])
        backend = str(doc["backend"])
    except FileNotFoundError:
        return ResumeResult(None, "skipped", detail=f"{sidecar} is gone")
    except (OSError, ValueError, KeyError, TypeError) as exc:
        _refuse(sidecar, {}, f"unreadable sidecar: {exc}")
        return ResumeResult(None, "refused", detail=f"unreadable sidecar {sidecar}: {exc}")
    if backend != client.base:
        return ResumeResult(run_id, "skipped", detail=f"belongs to backend {backend}")
    if owner != engine_id:
        return ResumeResult(run_id, "skipped", detail=f"belongs to engine {owner}, this is {engine_id}")
    if doc.get("n_channels") != N_CHANNELS or doc.get("row_bytes") != ROW_BYTES:
        detail = f"spill rows of {doc.get('n_channels')} channels, this engine writes {N_CHANNELS}"
        _refuse(sidecar, doc, detail)
        return ResumeResult(run_id, "refused", detail=detail)
    spill = sidecar.parent / str(doc.get("spill") or SPILL)
    recovered = recover_ring(sidecar.parent, spill.name)   # rows the writer had not copied yet
    try:
        fd = os.open(spill, os.O_RDONLY)
    except FileNotFoundError:   # died before the run started (or the file was removed): nothing to send
        remove_sidecar(sidecar.parent)
        return ResumeResult(run_id, "done", detail="no spill file")
    try:
        rows = os.fstat(fd).st_size // ROW_BYTES
        res = ResumeResult(run_id, "pending", rows=rows, from_ring=recovered)
        try:
            ans = _post(client, run_id, engine_id, 0, b"")
            res.stored_before = res.stored_after = int(ans.get("stored_until", 0))
            while res.stored_after < rows:
                a = res.stored_after
                b = min(rows, a + chunk_rows)
                ans = _post(client, run_id, engine_id, a, os.pread(fd, (b - a) * ROW_BYTES, a * ROW_BYTES))
                new = int(ans.get("stored_until", a))
                if new <= a:
                    res.state, res.detail = "stalled", f"the backend's stored_until stays at {new}"
                    return res
                res.stored_after = new
        except BackendUnavailable as exc:
            res.state, res.detail = "unavailable", str(exc)
            return res
        except BackendError as exc:
            if exc.status == 409 and "still running" in exc.detail:
                res.state, res.detail = "pending", "the run is still running on the backend (not failed yet)"
                return res
            res.state, res.detail = "refused", exc.detail
            _refuse(sidecar, doc, f"HTTP {exc.status}: {exc.detail}")
            return res
    finally:
        os.close(fd)
    res.state = "done"
    remove_sidecar(sidecar.parent)
    try:
        spill.unlink()
    except OSError:
        pass
    return res


def resume_all(client, engine_id: int, work_dir: Path, log: Callable[[str], None] | None = None,
               only: set[int] | None = None) -> list[ResumeResult]:
    """One pass over every sidecar in ``work_dir`` (``only``: these run ids); logs one line each."""
    out = []
    for sc in find_sidecars(work_dir):
        if only is not None:
            tail = sc.parent.name.removeprefix("run-")
            if not tail.isdigit() or int(tail) not in only:
                continue
        try:
            res = resume_one(client, engine_id, sc)
        except OSError as exc:   # the disk: keep the sidecar, say so
            res = ResumeResult(None, "stalled", detail=f"{sc}: {exc.strerror or exc}")
        out.append(res)
        if log is not None:
            log(res.line())
    return out


def _print(line: str) -> None:
    print(line, flush=True)


def resume_at_startup(client, engine_id: int, work_dir: Path, stop: threading.Event | None = None,
                      idle: Callable[[], bool] | None = None, period_s: float = 1.0,
                      log: Callable[[str], None] = _print) -> threading.Thread | None:
    """One pass now (before the engine takes work); if some runs must wait (still running on the
    backend, backend away), a daemon thread retries them every ``period_s`` while ``idle()``
    (no run executing) until they are done or ``stop`` is set. Returns that thread, or None."""
    try:
        first = resume_all(client, engine_id, work_dir, log)
    except Exception as exc:  # noqa: BLE001 - resuming old uploads must never keep the engine from working
        sys.stderr.write(f"qftlab engine: spill resume failed: {type(exc).__name__}: {exc}\n")
        return None
    waiting = {r.run_id for r in first if r.retry and r.run_id is not None}
    if not waiting:
        return None
    stop = stop or threading.Event()

    def _again():
        left = set(waiting)
        while left and not stop.wait(period_s):
            if idle is not None and not idle():
                continue
            try:
                results = resume_all(client, engine_id, work_dir, None, only=left)
            except Exception as exc:  # noqa: BLE001
                sys.stderr.write(f"qftlab engine: spill resume failed: {type(exc).__name__}: {exc}\n")
                continue
            seen = set()
            for r in results:
                seen.add(r.run_id)
                if not r.retry:
                    left.discard(r.run_id)
                    log(r.line())
            left &= seen   # a sidecar that disappeared is nobody's business any more

    t = threading.Thread(target=_again, name="spill-resume", daemon=True)
    t.start()
    return t
