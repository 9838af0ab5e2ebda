"""CSV of a run's signals, formatted a whole block of rows at a time (no per-value Python loop)."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np

from rt_engine.core.channels import CHANNEL_INDEX, CHANNEL_NAMES, N_CHANNELS, csv_header

__all__ = ["format_block", "signal_csv_header", "signal_csv_block", "parse_channels",
           "INDEX_COLUMNS", "indices_csv_rows", "BLOCK_ROWS"]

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


SIG_DIGITS = 15      # significant digits written (float64 holds 15.95): relative error < 1e-14
_PAD = 0
_LUT4 = np.array([[ord(c) for c in f"{i:04d}"] for i in range(10000)], dtype=np.uint8)


def _format_slow(a: np.ndarray) -> bytes:
    n, k = a.shape
    line = ",".join(["%r"] * k) + "\n"
    return ((line * n) % tuple(a.ravel().tolist())).encode()


def format_block(a: np.ndarray) -> bytes:
    """Rows of floats as CSV lines, formatted with array operations only.

    Each value is written in the shortest of ``d.ddd``/``d.ddde-N`` with ``SIG_DIGITS``
    significant digits (trailing zeros dropped; ``0`` for zero). The text of all values is laid
    out in a fixed-width byte grid and the padding is dropped in one boolean selection. Blocks
    with NaN/inf or extreme exponents fall back to Python's ``repr``.
    """
    a = np.ascontiguousarray(a, dtype=np.float64)
    if a.size == 0:
        return b""
    n, k = a.shape
    x = a.ravel()
    ax = np.abs(x)
    zero = ax == 0
    safe = np.where(zero, 1.0, ax)
    if not np.isfinite(x).all() or safe.min() < 1e-280 or safe.max() > 1e280:
        return _format_slow(a)
    P = SIG_DIGITS
    e = np.floor(np.log10(safe)).astype(np.int64)
    m = np.rint(safe * np.power(10.0, (P - 1) - e))
    low, high = m < 10.0 ** (P - 1), m >= 10.0**P          # log10 rounding at decade edges
    e = e - low + high
    m = np.where(low | high, np.rint(safe * np.power(10.0, (P - 1) - e)), m)
    over = m >= 10.0**P                                     # 9.99..95 rounding up a decade
    e, m = e + over, np.where(over, m / 10.0, m)
    mi = m.astype(np.int64)
    N = x.size
    # ASCII digits through a 4-digit lookup table (3 + 4 + 4 + 4 = 15 digits): 3 divisions
    g0, rest = np.divmod(mi, 10**12)
    rest = rest.astype(np.int64)
    g1, rest = np.divmod(rest, 10**8)
    g2, g3 = np.divmod(rest.astype(np.int32), 10**4)
    digits = np.empty((N, P), np.uint8)
    digits[:, 0:3] = _LUT4[g0][:, 1:]
    digits[:, 3:7] = _LUT4[g1]
    digits[:, 7:11] = _LUT4[g2]
    digits[:, 11:15] = _LUT4[g3]
    W = P + 8                                               # sign d . ddd e - eee sep
    buf = np.full((N, W), _PAD, np.uint8)
    buf[:, 0] = np.where(np.signbit(x) & ~zero, ord("-"), _PAD)
    buf[:, 1] = digits[:, 0]
    frac = digits[:, 1:]
    trailing = np.logical_and.accumulate(frac[:, ::-1] == 48, axis=1)[:, ::-1]
    buf[:, 3:P + 2] = np.where(trailing, _PAD, frac)
    buf[:, 2] = np.where(trailing[:, 0], _PAD, ord("."))
    ae = np.abs(e)
    has_e = e != 0
    buf[:, P + 2] = np.where(has_e, ord("e"), _PAD)
    buf[:, P + 3] = np.where(e < 0, ord("-"), _PAD)
    buf[:, P + 4] = np.where(has_e & (ae >= 100), ae // 100 + 48, _PAD)
    buf[:, P + 5] = np.where(has_e & (ae >= 10), ae // 10 % 10 + 48, _PAD)
    buf[:, P + 6] = np.where(has_e, ae % 10 + 48, _PAD)
    buf[zero, 1] = ord("0")
    buf[zero, 2:P + 7] = _PAD
    sep = np.full((n, k), ord(","), np.uint8)
    sep[:, -1] = ord("\n")
    buf[:, W - 1] = sep.ravel()
    flat = buf.ravel()
    return flat[flat != _PAD].tobytes()


def signal_csv_header(channels: list[str]) -> bytes:
    return (csv_header(channels) + "\n").encode()


def _rows(ch, cols, all_cols: bool, decimate: int) -> np.ndarray:
    a = np.frombuffer(ch.data, dtype="<f8").reshape(-1, N_CHANNELS)
    if decimate > 1:
        a = a[(-ch.start) % decimate::decimate]
    return a if all_cols else a[:, cols]


def signal_csv_block(chunks, channels: list[str], decimate: int = 1) -> bytes:
    """The CSV lines of these chunks' rows (every ``decimate``-th by row index), one block."""
    cols = [CHANNEL_INDEX[c] for c in channels]
    all_cols = cols == list(range(N_CHANNELS))
    rows = [_rows(ch, cols, all_cols, decimate) for ch in chunks]
    return format_block(np.concatenate(rows)) if rows else b""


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
