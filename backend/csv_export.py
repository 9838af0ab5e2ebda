"""CSV of a run's signals, formatted a whole block of rows at a time (no per-value Python loop)."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np

from rt_engine.channels import CHANNEL_INDEX, CHANNEL_NAMES, N_CHANNELS, csv_header

__all__ = ["format_block", "signal_csv", "parse_channels", "INDEX_COLUMNS", "indices_csv_rows"]

BLOCK_ROWS = 8192


def parse_channels(spec: str | None) -> list[str]:
    """``"t,x1"`` -> ["t", "x1"]; ValueError naming the unknown channel."""
    if not spec:
        return list(CHANNEL_NAMES)
    names = [c.strip() for c in spec.split(",") if c.strip()]
    bad = [c for c in names if c not in CHANNEL_INDEX]
    if bad or not names:
        raise ValueError(f"unknown channel(s) {bad}; known: {','.join(CHANNEL_NAMES)}")
    return names


def format_block(a: np.ndarray) -> str:
    """Rows of floats as CSV lines (shortest round-trip repr of each value)."""
    if a.size == 0:
        return ""
    n, k = a.shape
    line = ",".join(["%r"] * k) + "\n"
    return (line * n) % tuple(a.ravel().tolist())


def signal_csv(chunks, channels: list[str], decimate: int = 1) -> Iterator[bytes]:
    """Header, then every stored row (every ``decimate``-th by row index) of the chunks in order."""
    cols = [CHANNEL_INDEX[c] for c in channels]
    all_cols = cols == list(range(N_CHANNELS))
    yield (csv_header(channels) + "\n").encode()
    pending: list[np.ndarray] = []
    pending_rows = 0
    for ch in chunks:
        a = np.frombuffer(ch.data, dtype="<f8").reshape(-1, N_CHANNELS)
        if decimate > 1:
            a = a[(-ch.start) % decimate::decimate]
        if not all_cols:
            a = a[:, cols]
        pending.append(a)
        pending_rows += len(a)
        if pending_rows >= BLOCK_ROWS:
            yield format_block(np.concatenate(pending)).encode()
            pending, pending_rows = [], 0
    if pending:
        yield format_block(np.concatenate(pending)).encode()


INDEX_COLUMNS = [("J1", "-"), ("J2", "-"), ("J3", "cm"), ("J4", "m/s^2"), ("J5", "-"), ("J6", "N"),
                 ("tracking_delay_ms", "ms"), ("tracking_rms_pct", "%"), ("tracking_peak_pct", "%")]


def _num(v) -> str:
    if isinstance(v, bool) or v is None:
        return ""
    if isinstance(v, int | float) and math.isfinite(v):
        return repr(float(v))
    return ""


def indices_csv_rows(runs_with_indices) -> Iterator[str]:
    """Table-2 style: one line per run with J1..J6 and the tracking indices."""
    yield ",".join(["run_id", "record", "scale", "controller", "state"]
                   + [f"{n} [{u}]" for n, u in INDEX_COLUMNS]) + "\n"
    for run, ind in runs_with_indices:
        ind = ind or {}
        yield ",".join([str(run.id), run.record, _num(run.spec.get("scale")), run.controller, run.state]
                       + [_num(ind.get(n)) for n, _ in INDEX_COLUMNS]) + "\n"
