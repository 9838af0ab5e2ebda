"""HTTP answers shared by the routes: JSON rendered off the event loop with finite-safe floats.

FastAPI encodes a route's return value on the event loop (``jsonable_encoder``, then
``json.dumps``); for a long record or a run's signals that is seconds of a blocked loop and a
500 for a NaN. `json_response` renders the body where it is called -- a worker thread -- with
numpy arrays written a block of rows at a time (each block holds the GIL ~1 ms, so the loop and
the other threads keep running) and every non-finite float written as ``null``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator

import numpy as np
from fastapi import Response

__all__ = ["json_response", "json_bytes", "array_json_parts", "BLOCK_VALUES"]

BLOCK_VALUES = 8192   # floats per json.dumps call


def _finite_list(a: np.ndarray) -> list:
    if a.dtype.kind == "f" and not np.isfinite(a).all():
        obj = a.astype(object)
        obj[~np.isfinite(a)] = None
        return obj.tolist()
    return a.tolist()


def array_json_parts(a: np.ndarray) -> Iterator[str]:
    """The JSON text of an array (nested lists along its first axis), block by block."""
    a = np.asarray(a)
    if a.ndim == 0:
        yield json.dumps(_finite_list(a.reshape(1))[0])
        return
    per_row = max(1, int(np.prod(a.shape[1:])))
    rows = max(1, BLOCK_VALUES // per_row)
    yield "["
    for k in range(0, len(a), rows):
        text = json.dumps(_finite_list(a[k:k + rows]), separators=(",", ":"))
        yield ("," if k else "") + text[1:-1]
    yield "]"


def _parts(obj) -> Iterator[str]:
    if isinstance(obj, np.ndarray):
        yield from array_json_parts(obj)
    elif isinstance(obj, dict):
        yield "{"
        for i, (k, v) in enumerate(obj.items()):
            yield ("," if i else "") + json.dumps(str(k)) + ":"
            yield from _parts(v)
        yield "}"
    elif isinstance(obj, list | tuple):
        yield "["
        for i, v in enumerate(obj):
            if i:
                yield ","
            yield from _parts(v)
        yield "]"
    elif isinstance(obj, float | np.floating):
        yield repr(float(obj)) if math.isfinite(obj) else "null"
    elif isinstance(obj, np.integer | np.bool_):
        yield json.dumps(obj.item())
    else:
        yield json.dumps(obj)


def json_bytes(obj) -> bytes:
    """``obj`` (dicts, lists, numpy arrays, scalars) as JSON bytes; non-finite floats as null."""
    return "".join(_parts(obj)).encode()


def json_response(obj, status_code: int = 200) -> Response:
    """A JSON `Response` rendered now (call it from a worker thread, not the event loop)."""
    return Response(json_bytes(obj), status_code=status_code, media_type="application/json")
