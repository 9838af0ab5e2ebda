"""`qftlab simulate`: a virtual RTHT run of the paper's building, or the paper's Table 2.

One run prints its indices (``--json``: one JSON object), optionally writes every signal to CSV
(``--csv``) and an interactive Plotly page (``--plot``). ``--table`` re-simulates Table 2 (three
records x the two QFT laws, plus the baselines) beside the paper's values. Bad input exits 2
with one line naming the argument.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from qftlab.commands._common import CliError
from rt_engine.core.channels import csv_header
from rt_engine.core.model.ground_motion import (
    BUILTIN_RECORDS,
    DEFAULT_RECORD,
    DEFAULT_SCALE,
    RecordError,
    load_record,
)
from rt_engine.core.paper import EARTHQUAKE_NAMES, J_KEYS, PAPER_TABLE2, TRACKING_KEYS

__all__ = ["add_parser", "run", "PAPER_TABLE2", "TABLE_RECORDS", "TABLE_CONTROLLERS", "CONTROLLER_NAMES"]

CONTROLLER_NAMES = ("uncontrolled", "passive-off", "passive-on", "clipped-qft", "model-qft")
# The paper's Table 2 (experimental RTHT, every record scaled by 0.4): one owner, the core.
TABLE_RECORDS = ("elcentro", "lomaprieta", "northridge")
TABLE_CONTROLLERS = ("clipped-qft", "model-qft", "passive-off", "passive-on", "uncontrolled")
_EARTHQUAKE = EARTHQUAKE_NAMES
_CSV_FMT_DIGITS = 10           # significant digits per value in the CSV
_CSV_CHUNK = 10000             # rows formatted at a time


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``simulate`` on the ``qftlab`` sub-command parser."""
    p = subparsers.add_parser(
        "simulate", help="simulate a virtual RTHT run (or the paper's Table 2)",
        description=__doc__.splitlines()[0].split(": ", 1)[1])
    p.add_argument("--record", default=DEFAULT_RECORD, metavar="NAME|PATH",
                   help=f"built-in record ({', '.join(BUILTIN_RECORDS)}) or an AT2/CSV file "
                        f"(default {DEFAULT_RECORD})")
    p.add_argument("--scale", default=DEFAULT_SCALE, type=_float("--scale"),
                   help=f"amplitude scale of the record, > 0 (default {DEFAULT_SCALE}, the paper's)")
    p.add_argument("--controller", default="clipped-qft", choices=CONTROLLER_NAMES,
                   help="controller (default clipped-qft)")
    p.add_argument("--dt", type=_float("--dt"), default=None, metavar="TS",
                   help="loop step Ts in s (default 5e-4; RK4 needs Ts below its stability limit)")
    p.add_argument("--duration", type=_float("--duration"), default=None, metavar="S",
                   help="simulated time in s (default: the whole record)")
    p.add_argument("--controller-tf", default=None, metavar="JSON",
                   help='controller as {"gain": g, "zeros": [..], "poles": [..]} (complex as [re, im]), '
                        "inline JSON or a path to a JSON file; replaces Eq 39 / Eq 50")
    p.add_argument("--sc", type=_float("--sc"), default=None, help="clipped law's plant scale SC (175.1)")
    p.add_argument("--feedback-sign", type=int, choices=(-1, 1), default=None,
                   help="-1 negative feedback (default), +1 positive")
    p.add_argument("--no-coupling", action="store_true", help="leave out the c12/k12 coupling terms")
    p.add_argument("--csv", default=None, metavar="PATH", help="write every signal at full rate to CSV")
    p.add_argument("--plot", default=None, metavar="PATH.html", help="write an interactive Plotly page")
    p.add_argument("--table", action="store_true",
                   help="re-simulate the paper's Table 2 (3 records x controllers) beside its values")
    p.add_argument("--json", action="store_true", help="print one JSON object (no progress bar)")
    p.set_defaults(func=run)
    return p


def _float(arg: str):
    def conv(text: str) -> float:
        try:
            return float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    conv.__name__ = arg
    return conv


def _positive(value: float | None, arg: str, what: str) -> None:
    if value is not None and not (math.isfinite(value) and value > 0):
        raise CliError(f"{arg}: {what} must be finite and > 0, got {value!r}")


def _controller_tf(text: str | None) -> dict | None:
    if text is None:
        return None
    src = text
    if not text.lstrip().startswith("{"):
        path = Path(text)
        if not path.is_file():
            raise CliError(f"--controller-tf: neither inline JSON nor a readable file: {text!r}")
        try:
            src = path.read_text()
        except (OSError, UnicodeDecodeError) as exc:
            raise CliError(f"--controller-tf: cannot read {text!r}: {exc}") from None
    try:
        d = json.loads(src)
    except json.JSONDecodeError as exc:
        raise CliError(f"--controller-tf: invalid JSON ({exc.msg} at line {exc.lineno} column {exc.colno})") \
            from None
    if not isinstance(d, dict):
        raise CliError("--controller-tf: must be a JSON object {\"gain\", \"zeros\", \"poles\"}")
    return d


def _make_params(args, controller: str, scale: float):
    """SimulationParams from the arguments; core ValueErrors become one-line CliErrors."""
    from rt_engine.core.params import SimulationParams

    law = {}
    if args.sc is not None:
        law["sc"] = args.sc
    if args.feedback_sign is not None:
        law["feedback_sign"] = args.feedback_sign
    if args.no_coupling:
        law["coupling"] = False
    kw = {"controller": controller, "scale": scale, "law": law}
    if args.dt is not None:
        kw["dt"] = args.dt
    tf = _controller_tf(args.controller_tf)
    if tf is not None:
        kw["controller_tf"] = tf
    try:
        return SimulationParams(**kw)
    except ValueError as exc:
        raise CliError(_argument_error(exc)) from None


_FIELD_TO_ARG = (("dt", "--dt"), ("law.sc", "--sc"), ("law.feedback_sign", "--feedback-sign"),
                 ("law.coupling", "--no-coupling"), ("controller_tf", "--controller-tf"),
                 ("gain", "--controller-tf"), ("zeros", "--controller-tf"), ("poles", "--controller-tf"),
                 ("scale", "--scale"), ("controller", "--controller"), ("duration", "--duration"))


def _argument_error(exc: ValueError) -> str:
    """Prefix a core error with the CLI argument its field (``exc.loc``, as data) comes from."""
    message = str(exc)
    first = message.splitlines()[0] if message else "invalid value"
    loc = getattr(exc, "loc", ())   # rt_engine.core.errors.FieldError
    for field, arg in _FIELD_TO_ARG:
        parts = tuple(field.split("."))
        if loc[:len(parts)] == parts:
            return f"{arg}: {first}"
    return first


def _load(record: str, scale: float):
    try:
        return load_record(record, scale)
    except RecordError as exc:
        raise CliError(f"--record: {exc}") from None


def _simulate(record, params, duration, progress, reference):
    from rt_engine.core.simulate import simulate

    try:
        return simulate(record, params, duration=duration, progress=progress, reference=reference,
                        clock=time.monotonic)
    except ValueError as exc:
        raise CliError(_argument_error(exc)) from None


def write_csv(path: str | Path, signals: np.ndarray) -> Path:
    """Write sample rows with the channel/unit header, ``_CSV_CHUNK`` rows formatted at a time."""
    p = Path(path)
    s = np.asarray(signals, dtype=float)
    row_fmt = ",".join([f"%.{_CSV_FMT_DIGITS}g"] * s.shape[1]) + "\n"
    with p.open("w", encoding="ascii", newline="") as fh:
        fh.write(csv_header() + "\n")
        for start in range(0, s.shape[0], _CSV_CHUNK):
            chunk = s[start:start + _CSV_CHUNK]
            fh.write((row_fmt * chunk.shape[0]) % tuple(chunk.ravel()))
    return p


def _clean(obj):
    """JSON-safe: numpy scalars to Python, NaN/inf to None."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _clean(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def _check_output(path: str | None, arg: str) -> None:
    if path is None:
        return
    parent = Path(path).resolve().parent
    if not parent.is_dir():
        raise CliError(f"{arg}: directory {str(parent)!r} does not exist")
    if Path(path).is_dir() or path.endswith(("/", "\\")):
        raise CliError(f"{arg}: {path!r} is a directory; give a file name")


def run(args) -> int:
    """Run ``qftlab simulate``; returns the exit code."""
    _positive(args.scale, "--scale", "the amplitude scale")
    _positive(args.dt, "--dt", "the loop step Ts")
    _positive(args.duration, "--duration", "the duration")
    _positive(args.sc, "--sc", "SC")
    _check_output(args.csv, "--csv")
    _check_output(args.plot, "--plot")
    if args.table:
        if args.csv or args.plot:
            raise CliError("--table: cannot be combined with --csv or --plot (one run's outputs)")
        return _run_table(args)
    return _run_one(args)


def _run_one(args) -> int:
    from qftlab.progress import Progress

    record = _load(args.record, args.scale)
    params = _make_params(args, args.controller, args.scale)
    with Progress(f"simulate {record.name} {args.controller}", enabled=not args.json) as bar:
        res = _simulate(record, params, args.duration, bar, reference=args.controller != "uncontrolled")
    ctrl_tf = params.effective_controller()
    out = {
        "record": record.name, "record_source": record.source, "scale": record.scale,
        "controller": params.controller,
        "controller_tf": None if ctrl_tf is None else ctrl_tf.to_dict(),
        "law": params.law.to_dict(), "dt": res.dt, "steps": int(res.steps),
        "duration_s": float(res.steps * res.dt), "wall_s": float(res.wall_s),
        "realtime_factor": float(res.steps * res.dt / res.wall_s) if res.wall_s > 0 else None,
        "indices": dict(res.indices), "reference": dict(res.reference or {}),
    }
    if args.csv:
        t0 = time.monotonic()
        try:
            write_csv(args.csv, res.signals)
        except OSError as exc:
            raise CliError(f"--csv: cannot write {args.csv!r}: {exc.strerror or exc}") from None
        out["csv"] = {"path": str(args.csv), "rows": int(res.signals.shape[0]),
                      "write_s": time.monotonic() - t0}
    if args.plot:
        from qftlab.plots import write_run_html

        title = f"qftlab simulate — {record.name} × {record.scale:g}, {params.controller}"
        keys = ("record", "scale", "controller", "dt", "steps", "indices", "reference")
        meta = _clean({k: out[k] for k in keys})
        try:
            write_run_html(args.plot, res.signals, title, meta=meta)
        except OSError as exc:
            raise CliError(f"--plot: cannot write {args.plot!r}: {exc.strerror or exc}") from None
        out["plot"] = str(args.plot)
    out = _clean(out)
    if args.json:
        sys.stdout.write(json.dumps(out, allow_nan=False) + "\n")
    else:
        sys.stdout.write(_format_run(out))
    return 0


def _fmt(v, digits: int = 4) -> str:
    if v is None:
        return "—"
    return f"{v:.{digits}g}" if abs(v) < 1e4 else f"{v:.1f}"


def _format_run(out: dict) -> str:
    idx = out["indices"]
    lines = [f"record {out['record']} × {out['scale']:g}  controller {out['controller']}  "
             f"dt {out['dt']:g} s  steps {out['steps']}  wall {out['wall_s']:.3f} s"]
    units = {"J3": " cm", "J4": " m/s²", "J6": " N", "tracking_delay_ms": " ms", "tracking_rms_pct": " %",
             "tracking_peak_pct": " %", "uncontrolled_peak_acc": " m/s²", "uncontrolled_rms_acc": " m/s²"}
    for key in (*J_KEYS, *TRACKING_KEYS, "uncontrolled_peak_acc", "uncontrolled_rms_acc"):
        if key in idx:
            lines.append(f"  {key:22s} {_fmt(idx[key])}{units.get(key, '') if idx[key] is not None else ''}")
    for key in ("csv", "plot"):
        if key in out:
            lines.append(f"  wrote {key}: {out[key]['path'] if key == 'csv' else out[key]}")
    return "\n".join(lines) + "\n"


def _run_table(args) -> int:
    from qftlab.progress import Progress
    from rt_engine.core.indices import compute_indices, reference_values

    t_start = time.monotonic()
    rows = []
    n_runs = len(TABLE_RECORDS) * len(TABLE_CONTROLLERS)
    params_by = {c: _make_params(args, c, args.scale) for c in TABLE_CONTROLLERS}
    with Progress("Table 2", enabled=not args.json) as bar:
        done = 0
        for rec_name in TABLE_RECORDS:
            record = _load(rec_name, args.scale)
            bar.set_description(f"Table 2: {rec_name} uncontrolled")
            unc = _simulate(record, params_by["uncontrolled"], args.duration, None, reference=False)
            ref = reference_values(unc.signals)
            for ctrl in TABLE_CONTROLLERS:
                if ctrl == "uncontrolled":
                    res = unc
                else:
                    bar.set_description(f"Table 2: {rec_name} {ctrl}")
                    res = _simulate(record, params_by[ctrl], args.duration, None, reference=False)
                idx = compute_indices(res.signals, ref, params_by[ctrl])
                rows.append({"record": rec_name, "earthquake": _EARTHQUAKE[rec_name], "controller": ctrl,
                             "indices": idx, "paper": PAPER_TABLE2.get((rec_name, ctrl)),
                             "steps": int(res.steps), "wall_s": float(res.wall_s)})
                done += 1
                bar(done, n_runs)
    out = _clean({"table": "Table 2", "scale": args.scale, "dt": params_by["clipped-qft"].dt,
                  "duration": args.duration, "records": list(TABLE_RECORDS),
                  "controllers": list(TABLE_CONTROLLERS), "rows": rows,
                  "wall_s": time.monotonic() - t_start,
                  "note": "paper values are experimental (real damper and actuator): compare trends"})
    if args.json:
        sys.stdout.write(json.dumps(out, allow_nan=False) + "\n")
    else:
        sys.stdout.write(format_table(out))
    return 0


def format_table(out: dict) -> str:
    """Text layout of Table 2: each cell ``simulated (paper)``."""
    head = f"{'Earthquake':12s} {'Controller':14s}" + "".join(f"{k + u:>18s}" for k, u in zip(
        J_KEYS, ("", "", " (cm)", " (m/s²)", "", " (N)"), strict=True))
    lines = [f"Table 2 re-simulated: scale {out['scale']:g}, dt {out['dt']:g} s; cells: simulated (paper)",
             head, "-" * len(head)]
    last = None
    for row in out["rows"]:
        quake = row["earthquake"] if row["record"] != last else ""
        last = row["record"]
        cells = []
        for k in J_KEYS:
            sim = row["indices"][k]
            paper = row["paper"][k] if row["paper"] else None
            cell = _fmt(sim, 3) + ("" if paper is None else f" ({paper:g})")
            cells.append(f"{cell:>18s}")
        lines.append(f"{quake:12s} {row['controller']:14s}" + "".join(cells))
    lines.append(out["note"] + f"; wall {out['wall_s']:.1f} s")
    return "\n".join(lines) + "\n"

