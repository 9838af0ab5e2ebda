"""Writers of a `Table`: MATLAB .mat (scipy.io), HDF5 (h5py), .zip of CSV + JSON metadata, CSV.

Each writes to an anonymous temporary file and returns it rewound; the route streams it and
closes it. Layouts (docs/exports.md):

- ``.mat``: struct ``<group>`` (one column vector per channel/column; text columns as cell
  arrays), structs ``units`` and ``descriptions`` with the same fields, cell ``columns`` (the
  original names, in order), struct ``meta`` (the metadata, nested; null as []) and the same
  metadata as the JSON text ``meta_json``. ``S = load('run-17-elcentro-model-qft.mat'); S.signals.x1``.
- ``.h5``: group ``/<group>`` with one dataset per column (attributes ``unit``, ``description``),
  group ``/meta`` (the metadata: numbers and strings as attributes, objects as sub-groups,
  lists of objects as JSON text) and the root attribute ``meta_json``.
- ``.zip``: ``<stem>.csv`` (header ``name [unit]``) and ``<stem>.json`` (the metadata, with the
  units of each column).
"""

from __future__ import annotations

import csv
import io
import json
import math
import re
import tempfile
import zipfile

import numpy as np

from backend.csv_export import format_block
from backend.exports.tables import Table

__all__ = ["FORMATS", "MEDIA_TYPES", "write", "csv_bytes_iter", "json_default"]

FORMATS = ("mat", "h5", "zip", "csv")
MEDIA_TYPES = {"mat": "application/x-matlab-data", "h5": "application/x-hdf5", "zip": "application/zip",
               "csv": "text/csv"}
CSV_BLOCK = 8192


def json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def _json(meta: dict) -> str:
    return json.dumps(_finite(meta), default=json_default, indent=1)


def _finite(v):
    """NaN/inf are not JSON: null."""
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _finite(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_finite(x) for x in v]
    return v


# ---- MATLAB
def _field(name: str, used: set) -> str:
    """A MATLAB identifier for ``name`` (letters first, alphanumerics and _, at most 63), unique."""
    f = re.sub(r"\W", "_", str(name))
    if not f or not f[0].isalpha():
        f = "x" + f
    f = f[:60]
    base, i = f, 1
    while f in used:
        f, i = f"{base}_{i}", i + 1
    used.add(f)
    return f


def _matlab(v):
    if v is None:
        return np.zeros((0, 0))
    if isinstance(v, bool | np.bool_):
        return bool(v)
    if isinstance(v, int | float | str | np.ndarray | np.generic):
        return v
    if isinstance(v, dict):
        used: set = set()
        out = {_field(k, used): _matlab(x) for k, x in v.items()}
        return out if out else np.zeros((0, 0))
    if isinstance(v, list | tuple):
        if v and all(isinstance(x, int | float) and not isinstance(x, bool) for x in v):
            return np.array(v, dtype=np.float64)
        cell = np.empty((len(v),), dtype=object)
        for i, x in enumerate(v):
            cell[i] = _matlab(x)
        return cell
    return str(v)


def _cell(strings: list[str]) -> np.ndarray:
    a = np.empty((len(strings),), dtype=object)
    a[:] = list(strings)
    return a


def _write_mat(t: Table, f) -> None:
    from scipy.io import savemat

    used: set = set()
    fields = {name: _field(name, used) for name in t.columns}
    data = {fields[n]: (c if isinstance(c, np.ndarray) else _cell(c)) for n, c in t.columns.items()}
    savemat(f, {t.group: data,
                "units": {fields[n]: t.units.get(n, "") for n in t.columns},
                "descriptions": {fields[n]: t.descriptions.get(n, "") for n in t.columns},
                "columns": _cell(list(t.columns)),
                "meta": _matlab(_finite(t.meta)), "meta_json": _json(t.meta)},
            long_field_names=True, do_compression=True, oned_as="column")


# ---- HDF5
def _h5_key(k) -> str:
    return str(k).replace("/", "_") or "_"


def _h5_meta(g, d: dict) -> None:
    import h5py

    for k, v in d.items():
        k = _h5_key(k)
        if isinstance(v, dict):
            _h5_meta(g.create_group(k), v)
        elif v is None:
            g.attrs[k] = h5py.Empty("f8")
        elif isinstance(v, bool):
            g.attrs[k] = np.bool_(v)
        elif isinstance(v, int | float | str):
            g.attrs[k] = v
        elif isinstance(v, list | tuple) and v and all(
                isinstance(x, int | float) and not isinstance(x, bool) for x in v):
            g.attrs[k] = np.array(v, dtype=np.float64)
        elif isinstance(v, list | tuple) and v and all(isinstance(x, str) for x in v):
            g.attrs.create(k, list(v), dtype=h5py.string_dtype())
        else:
            g.attrs[k] = json.dumps(_finite(v), default=json_default)


def _write_h5(t: Table, f) -> None:
    import h5py

    with h5py.File(f, "w") as h:
        g = h.create_group(t.group)
        for name, col in t.columns.items():
            if isinstance(col, np.ndarray):
                ds = g.create_dataset(_h5_key(name), data=col, compression="gzip" if len(col) > 64 else None)
            else:
                ds = g.create_dataset(_h5_key(name), data=list(col), dtype=h5py.string_dtype())
            ds.attrs["unit"] = t.units.get(name, "")
            ds.attrs["description"] = t.descriptions.get(name, "")
        g.attrs.create("columns", list(t.columns), dtype=h5py.string_dtype())
        _h5_meta(h.create_group("meta"), _finite(t.meta))
        h.attrs["meta_json"] = _json(t.meta)


# ---- CSV and zip
def _header(t: Table) -> list[str]:
    return [f"{n} [{t.units[n]}]" if t.units.get(n) else n for n in t.columns]


def csv_bytes_iter(t: Table):
    """The table as CSV, a block of rows at a time (numbers in full precision, "" for none)."""
    cols = list(t.columns.values())
    if all(isinstance(c, np.ndarray) for c in cols):
        yield (",".join(_header(t)) + "\n").encode()
        a = np.column_stack(cols) if cols else np.zeros((0, 0))
        for i in range(0, t.n_rows, CSV_BLOCK):
            yield format_block(a[i:i + CSV_BLOCK])
        return
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(_header(t))
    for i in range(t.n_rows):
        w.writerow(["" if isinstance(c[i], float) and not math.isfinite(c[i])
                    else (repr(float(c[i])) if isinstance(c, np.ndarray) else c[i]) for c in cols])
        if i % 1000 == 999:
            yield buf.getvalue().encode()
            buf.seek(0)
            buf.truncate()
    yield buf.getvalue().encode()


def _write_csv(t: Table, f) -> None:
    for b in csv_bytes_iter(t):
        f.write(b)


def _write_zip(t: Table, f) -> None:
    meta = {**t.meta, "columns": [{"name": n, "unit": t.units.get(n, ""),
                                   "description": t.descriptions.get(n, "")} for n in t.columns],
            "csv": f"{t.stem}.csv"}
    # level 1: several times faster than the default 6 on CSV text, a few % larger
    with zipfile.ZipFile(f, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=1) as z:
        with z.open(f"{t.stem}.csv", "w", force_zip64=True) as out:
            _write_csv(t, out)
        z.writestr(f"{t.stem}.json", _json(meta))


_WRITERS = {"mat": _write_mat, "h5": _write_h5, "zip": _write_zip, "csv": _write_csv}


def write(t: Table, fmt: str):
    """The table in ``fmt`` as a rewound temporary file (the caller closes it)."""
    f = tempfile.TemporaryFile()
    try:
        _WRITERS[fmt](t, f)
        f.seek(0)
    except BaseException:
        f.close()
        raise
    return f
