"""Ground motions: PEER AT2 and two-column CSV parsers, the built-in records, scaling, resampling.

A :class:`GroundMotion` holds a record as recorded (accelerations in g at a uniform step) plus
the amplitude scale of the experiment (the paper uses 0.4). ``.accel`` gives the scaled record
in m/s^2 (g = 9.80665 m/s^2); ``.resample(dt)`` gives it at the loop step.

The parsers work on text (pure); :func:`load_record` is the one thin wrapper that reads a file
(a built-in record by name, or a user's AT2/CSV path). Every problem in a file raises
:class:`RecordError` naming the file, the line number and the problem.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rt_engine.core.errors import FieldError, format_loc

__all__ = [
    "G", "DEFAULT_SCALE", "DEFAULT_RECORD", "DATA_DIR", "BUILTIN_RECORDS",
    "RecordError", "GroundMotion", "parse_at2", "parse_csv", "parse_record", "load_record",
    "check_scale",
]

G = 9.80665                 # m/s^2 per g
DEFAULT_SCALE = 0.4         # the paper's amplitude scale
DEFAULT_RECORD = "elcentro"
DATA_DIR = Path(__file__).resolve().parent.parent / "data" / "ground_motions"

# Built-in records (provenance: rt_engine/core/data/ground_motions/README.md). npts, dt, pga_g and
# t_pga_s are computed from the files; tests check the loader reproduces them.
BUILTIN_RECORDS: dict[str, dict] = {
    "elcentro": {
        "file": "IELC180_legacy.AT2", "event": "Imperial Valley 1940", "station": "El Centro Array #9",
        "component": "180 (N-S)", "processing": "legacy PEER (HP 0.2 Hz / LP 15 Hz)",
        "npts": 4000, "dt": 0.01, "pga_g": 0.3129, "t_pga_s": 2.15,
    },
    "elcentro-ngawest2": {
        "file": "RSN6_IMPVALL_ELC180.AT2", "event": "Imperial Valley-02 1940",
        "station": "El Centro Array #9", "component": "180", "processing": "NGA-West2 RSN6",
        "npts": 5372, "dt": 0.01, "pga_g": 0.2808, "t_pga_s": 2.18,
    },
    "lomaprieta": {
        "file": "RSN753_LOMAP_CLS000.AT2", "event": "Loma Prieta 1989", "station": "Corralitos",
        "component": "000", "processing": "NGA-West2 RSN753",
        "npts": 7997, "dt": 0.005, "pga_g": 0.6447, "t_pga_s": 2.62,
    },
    "lomaprieta-gilroy3": {
        "file": "LOMAP_G03000_legacy.AT2", "event": "Loma Prieta 1989", "station": "Gilroy Array #3",
        "component": "000", "processing": "legacy PEER (FEMA P695 far-field set)",
        "npts": 7989, "dt": 0.005, "pga_g": 0.5550, "t_pga_s": 5.12,
    },
    "northridge": {
        "file": "RSN1086_NORTHR_SYL360.AT2", "event": "Northridge-01 1994 (main shock)",
        "station": "Sylmar - Olive View Med FF", "component": "360 (N-S)", "processing": "NGA-West2 RSN1086",
        "npts": 2000, "dt": 0.02, "pga_g": 0.8434, "t_pga_s": 4.20,
    },
}

_HEADER_SEARCH_LINES = 12   # the NPTS/DT line must be within the first lines of an AT2 file
_NPTS_RE = re.compile(r"NPTS\s*=\s*([0-9]+)", re.IGNORECASE)
_DT_RE = re.compile(r"DT\s*=\s*([-+0-9.EeDd]+)", re.IGNORECASE)


class RecordError(FieldError):
    """A bad ground-motion record or argument; the message names the file, line and problem.

    Attributes ``source`` (file or record name) and ``line`` (1-based, or None) are kept too;
    ``loc`` is the spec field at fault (``("record",)``, or ``("scale",)``, ``("dt",)``,
    ``("duration",)`` for a bad argument) and ``msg`` the message without that field's name.
    """

    def __init__(self, problem: str, source: str | None = None, line: int | None = None,
                 loc: tuple = ("record",)):
        self.problem, self.source, self.line = problem, source, line
        where = source or "record"
        if line is not None:
            where += f", line {line}"
        text = f"{where}: {problem}"
        ValueError.__init__(self, text)
        self.loc = tuple(loc)
        self.msg = problem if where == format_loc(self.loc) else text

    def __reduce__(self):
        return RecordError, (self.problem, self.source, self.line, self.loc)


def check_scale(scale: float) -> float:
    """Validate an amplitude scale: a finite number > 0.

    Parameters
    ----------
    scale : float
        Amplitude factor applied to the record.

    Returns
    -------
    float
        ``scale`` as a float.

    Raises
    ------
    RecordError
        If ``scale`` is not a number, not finite or not > 0.
    """
    try:
        value = float(scale)
    except (TypeError, ValueError):
        raise RecordError(f"scale must be a number, got {scale!r}", "scale", loc=("scale",)) from None
    if not math.isfinite(value) or value <= 0.0:
        raise RecordError(f"scale must be finite and > 0, got {scale!r}", "scale", loc=("scale",))
    return value


@dataclass(frozen=True)
class GroundMotion:
    """One horizontal ground-acceleration record at a uniform step.

    Parameters
    ----------
    name : str
        Built-in name (``elcentro``, ...) or the stem of a user file.
    dt : float
        Sample step of the record [s], > 0.
    accel_g : numpy.ndarray
        Acceleration as recorded [g], 1-D, finite; sample ``k`` is at ``t = k*dt``.
    scale : float
        Amplitude scale of the experiment (default 0.4); finite and > 0.
    source : str
        Where the record came from (file name, provenance).
    units : str
        Units of the source file's acceleration column (``accel_g`` is always in g).
    """

    name: str
    dt: float
    accel_g: np.ndarray = field(repr=False)
    scale: float = DEFAULT_SCALE
    source: str = ""
    units: str = "g"

    def __post_init__(self):
        src = self.source or self.name
        dt = float(self.dt)
        if not math.isfinite(dt) or dt <= 0.0:
            raise RecordError(f"dt must be finite and > 0, got {self.dt!r}", src)
        a = np.array(self.accel_g, dtype=float).ravel()
        if a.size < 2:
            raise RecordError(f"a record needs at least 2 samples, got {a.size}", src)
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise RecordError(f"sample {bad[0]} is not finite ({a[bad[0]]})", src)
        a.setflags(write=False)
        object.__setattr__(self, "dt", dt)
        object.__setattr__(self, "accel_g", a)
        object.__setattr__(self, "scale", check_scale(self.scale))

    @property
    def npts(self) -> int:
        """Number of samples."""
        return int(self.accel_g.size)

    @property
    def accel(self) -> np.ndarray:
        """Scaled acceleration [m/s^2]: ``scale * accel_g * G``."""
        return self.accel_g * (G * self.scale)

    @property
    def time(self) -> np.ndarray:
        """Sample times [s], starting at 0."""
        return np.arange(self.npts) * self.dt

    @property
    def duration(self) -> float:
        """Time of the last sample [s], ``(npts - 1) * dt``."""
        return (self.npts - 1) * self.dt

    @property
    def pga_g(self) -> float:
        """Peak ground acceleration of the record as recorded [g] (not scaled)."""
        return float(np.max(np.abs(self.accel_g)))

    @property
    def scaled_pga_g(self) -> float:
        """Peak ground acceleration after scaling [g]."""
        return self.pga_g * self.scale

    @property
    def t_pga(self) -> float:
        """Time of the (first) peak absolute acceleration [s]."""
        return float(np.argmax(np.abs(self.accel_g)) * self.dt)

    def with_scale(self, scale: float) -> GroundMotion:
        """Return the same record with another amplitude scale."""
        return GroundMotion(self.name, self.dt, self.accel_g, scale, self.source, self.units)

    def resample(self, dt: float, duration: float | None = None) -> np.ndarray:
        """Scaled acceleration [m/s^2] at a new step, by linear interpolation.

        Parameters
        ----------
        dt : float
            New step [s] (the loop step Ts), finite and > 0.
        duration : float, optional
            Length of the output [s]. Default: the record's duration. The output has
            ``floor(duration/dt + 1e-9) + 1`` samples at ``t = k*dt``; it starts at t = 0 and
            ends at the last step not after ``duration``. Samples after the record's last
            sample (only when ``duration`` exceeds it) are 0: the ground is at rest after the
            record. No extrapolation is done.

        Returns
        -------
        numpy.ndarray
            The scaled ground acceleration at the new step.
        """
        step = float(dt)
        if not math.isfinite(step) or step <= 0.0:
            raise RecordError(f"dt must be finite and > 0, got {dt!r}", "dt", loc=("dt",))
        length = self.duration if duration is None else float(duration)
        if not math.isfinite(length) or length <= 0.0:
            raise RecordError(f"duration must be finite and > 0, got {duration!r}", "duration",
                              loc=("duration",))
        n = int(math.floor(length / step + 1e-9)) + 1
        t = np.arange(n) * step
        return np.interp(t, self.time, self.accel, right=0.0)

    def to_dict(self) -> dict:
        """JSON-serialisable form (``from_dict`` inverts it)."""
        return {"name": self.name, "dt": self.dt, "accel_g": self.accel_g.tolist(), "scale": self.scale,
                "source": self.source, "units": self.units}

    @classmethod
    def from_dict(cls, d: dict) -> GroundMotion:
        """Build a record from ``to_dict()`` output (``scale`` defaults to 0.4)."""
        try:
            return cls(str(d["name"]), d["dt"], d["accel_g"], d.get("scale", DEFAULT_SCALE),
                       str(d.get("source", "")), str(d.get("units", "g")))
        except KeyError as exc:
            raise RecordError(f"missing field {exc.args[0]!r}", "record") from None
        except (TypeError, ValueError) as exc:
            if isinstance(exc, RecordError):
                raise
            raise RecordError(f"bad record data: {exc}", "record") from None


def _number(token: str, source: str, line: int, what: str = "value") -> float:
    try:
        value = float(token.replace("D", "E").replace("d", "e"))
    except ValueError:
        raise RecordError(f"non-numeric {what} {token!r}", source, line) from None
    if not math.isfinite(value):
        raise RecordError(f"{what} {token!r} is not finite (NaN/inf)", source, line)
    return value


def _at2_header(lines: list[str], source: str) -> tuple[int, int, float]:
    """Find the NPTS/DT line: (index of that line, npts, dt)."""
    for i, text in enumerate(lines[:_HEADER_SEARCH_LINES]):
        if "NPTS" not in text.upper():
            continue
        m_n, m_dt = _NPTS_RE.search(text), _DT_RE.search(text)
        if m_n is None and "=" not in text:      # oldest PEER style: "  4000   0.01000   NPTS, DT"
            nums = re.findall(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[EeDd][-+]?\d+)?", text)
            if len(nums) < 2:
                raise RecordError("header line names NPTS, DT but does not give both numbers", source, i + 1)
            npts_tok, dt_tok = nums[0], nums[1]
        else:
            if m_n is None:
                raise RecordError("header line has no 'NPTS=<integer>'", source, i + 1)
            if m_dt is None:
                raise RecordError("missing DT in header (expected 'DT= <step> SEC')", source, i + 1)
            npts_tok, dt_tok = m_n.group(1), m_dt.group(1).rstrip(",")
        npts_f = _number(npts_tok, source, i + 1, "NPTS")
        if npts_f != int(npts_f) or npts_f < 2:
            raise RecordError(f"NPTS must be an integer >= 2, got {npts_tok!r}", source, i + 1)
        dt = _number(dt_tok, source, i + 1, "DT")
        if dt <= 0.0:
            raise RecordError(f"DT must be > 0, got {dt_tok!r}", source, i + 1)
        return i, int(npts_f), dt
    raise RecordError(
        f"missing NPTS in header (expected a line like 'NPTS=  4000, DT= .01000 SEC' "
        f"within the first {_HEADER_SEARCH_LINES} lines)", source, min(len(lines), _HEADER_SEARCH_LINES))


def parse_at2(text: str, name: str, scale: float = DEFAULT_SCALE, source: str | None = None) -> GroundMotion:
    """Parse a PEER AT2 acceleration file (both header styles).

    Accepts the NGA-West2 header ``NPTS=   5372, DT=   .0100 SEC,``, the legacy
    ``NPTS=  4000, DT= .01000 SEC`` and the oldest ``4000  .01000  NPTS, DT`` line, found in the
    first lines of the file; every line after it holds values in g (any count per line).

    Parameters
    ----------
    text : str
        File contents.
    name : str
        Record name (also used in error messages unless ``source`` is given).
    scale : float
        Amplitude scale, finite and > 0.
    source : str, optional
        File name for messages and ``GroundMotion.source``.

    Returns
    -------
    GroundMotion

    Raises
    ------
    RecordError
        Empty file, missing NPTS/DT, non-numeric or NaN/inf value, NPTS not matching the
        number of values (names the line).
    """
    src = source or name
    if not text.strip():
        raise RecordError("empty file", src, 1)
    lines = text.splitlines()
    hdr, npts, dt = _at2_header(lines, src)
    values: list[float] = []
    last_line = hdr + 1
    for i in range(hdr + 1, len(lines)):
        tokens = lines[i].replace(",", " ").split()
        if not tokens:
            continue
        for tok in tokens:
            if len(values) == npts:
                raise RecordError(f"more values than NPTS={npts} (header line {hdr + 1}): "
                                  f"extra value {tok!r}", src, i + 1)
            values.append(_number(tok, src, i + 1))
        last_line = i + 1
    if len(values) != npts:
        raise RecordError(f"NPTS mismatch: header line {hdr + 1} says NPTS={npts} but "
                          f"{len(values)} values were found", src, last_line)
    return GroundMotion(name, dt, np.asarray(values), scale, src, "g")


_CSV_SPLIT = re.compile(r"[,;\s]+")
_UNITS = (("cm/s", 0.01 / G, "cm/s^2"), ("gal", 0.01 / G, "cm/s^2"), ("m/s", 1.0 / G, "m/s^2"))


def _csv_units(header: str) -> tuple[float, str]:
    """Factor to g from the acceleration column's header (g unless it says m/s^2 or cm/s^2)."""
    cols = [c for c in re.split(r"[,;\t]", header) if c.strip()]
    if len(cols) < 2:
        cols = header.split()
    col = cols[-1].lower() if cols else ""
    for key, factor, label in _UNITS:
        if key in col:
            return factor, label
    return 1.0, "g"


def parse_csv(text: str, name: str, scale: float = DEFAULT_SCALE, source: str | None = None,
              rtol: float = 1e-3) -> GroundMotion:
    """Parse a two-column CSV record: time [s], acceleration [g].

    Separators: comma, semicolon, tab or spaces. Blank lines and lines starting with ``#``
    are skipped. The first non-blank line may be a header; if its second column mentions
    ``m/s^2`` or ``cm/s^2`` (or ``gal``) the values are converted to g, otherwise g is assumed.
    The time step must be uniform: every step within ``rtol`` (relative) of the first one;
    the record's t = 0 is its first row.

    Parameters
    ----------
    text : str
        File contents.
    name : str
        Record name.
    scale : float
        Amplitude scale, finite and > 0.
    source : str, optional
        File name for messages.
    rtol : float
        Allowed relative deviation of each time step from the first.

    Returns
    -------
    GroundMotion

    Raises
    ------
    RecordError
        Empty file, wrong column count, non-numeric or NaN/inf value, fewer than 2 rows,
        time not increasing or step not uniform (names the line).
    """
    src = source or name
    if not text.strip():
        raise RecordError("empty file", src, 1)
    factor, units = 1.0, "g"
    times: list[float] = []
    acc: list[float] = []
    line_of: list[int] = []
    seen_content = False
    for i, raw in enumerate(text.splitlines()):
        s = raw.strip()
        if not s or s.startswith("#"):
            continue
        tokens = [t for t in _CSV_SPLIT.split(s) if t]
        if not seen_content:
            seen_content = True
            try:
                [float(t) for t in tokens]
            except ValueError:          # a header line
                factor, units = _csv_units(s)
                continue
        if len(tokens) != 2:
            raise RecordError(f"expected 2 columns (time [s], acceleration [g]), found {len(tokens)}",
                              src, i + 1)
        times.append(_number(tokens[0], src, i + 1, "time"))
        acc.append(_number(tokens[1], src, i + 1, "acceleration"))
        line_of.append(i + 1)
    if len(times) < 2:
        raise RecordError(f"need at least 2 data rows, found {len(times)}", src, (line_of or [1])[-1])
    t = np.asarray(times)
    steps = np.diff(t)
    dt = float(steps[0])
    if dt <= 0.0:
        raise RecordError(f"time must increase: {t[1]} after {t[0]}", src, line_of[1])
    bad = np.flatnonzero(np.abs(steps - dt) > rtol * dt)
    if bad.size:
        k = int(bad[0])
        raise RecordError(f"non-uniform time step: {steps[k]:.6g} s from t={t[k]:.6g} s, the first step "
                          f"was {dt:.6g} s (a uniform step is required; resample the record first)",
                          src, line_of[k + 1])
    dt = float((t[-1] - t[0]) / (t.size - 1))       # the mean step: robust to printed rounding
    return GroundMotion(name, dt, np.asarray(acc) * factor, scale, src, units)


def parse_record(text: str, name: str, scale: float = DEFAULT_SCALE, source: str | None = None,
                 fmt: str | None = None) -> GroundMotion:
    """Parse AT2 or CSV text: by ``fmt`` (``"at2"``/``"csv"``), else by sniffing for ``NPTS``.

    See :func:`parse_at2` and :func:`parse_csv`.
    """
    if fmt is None:
        head = "\n".join(text.splitlines()[:_HEADER_SEARCH_LINES]).upper()
        fmt = "at2" if "NPTS" in head else "csv"
    fmt = fmt.lower()
    if fmt == "at2":
        return parse_at2(text, name, scale, source)
    if fmt == "csv":
        return parse_csv(text, name, scale, source)
    raise RecordError(f"unknown record format {fmt!r} (use 'at2' or 'csv')", source or name)


def load_record(name_or_path: str | Path, scale: float = DEFAULT_SCALE) -> GroundMotion:
    """Load a built-in record by name or a user's AT2/CSV file by path.

    Parameters
    ----------
    name_or_path : str or pathlib.Path
        One of ``BUILTIN_RECORDS`` (``elcentro``, ``elcentro-ngawest2``, ``lomaprieta``,
        ``lomaprieta-gilroy3``, ``northridge``), or a path. Format by extension (``.at2`` →
        AT2, ``.csv`` → CSV), otherwise sniffed (an ``NPTS`` header line means AT2).
    scale : float
        Amplitude scale, finite and > 0 (default 0.4, the paper's).

    Returns
    -------
    GroundMotion

    Raises
    ------
    RecordError
        Unknown name / missing file, unreadable or binary file, or any parse problem.
    """
    scale = check_scale(scale)
    key = str(name_or_path)
    if key in BUILTIN_RECORDS:
        info = BUILTIN_RECORDS[key]
        path = DATA_DIR / info["file"]
        text = path.read_text(encoding="ascii")
        return parse_at2(text, key, scale, source=f"{info['file']} (PEER; {info['processing']})")
    path = Path(name_or_path)
    if not path.exists():
        raise RecordError(f"unknown record: not a built-in name ({', '.join(BUILTIN_RECORDS)}) "
                          f"and no such file", key)
    if not path.is_file():
        raise RecordError("not a regular file", key)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise RecordError(f"cannot read file: {exc.strerror or exc}", key) from None
    if b"\x00" in data[:4096]:
        raise RecordError("not a text file (binary data)", key, 1)
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError:
        text = data.decode("latin-1")
    suffix = path.suffix.lower()
    fmt = "at2" if suffix == ".at2" else "csv" if suffix == ".csv" else None
    return parse_record(text, path.stem, scale, source=str(path), fmt=fmt)
