"""Errors that name the bad input's field as data, not only in their text.

Every checked input of the core (a run spec, simulation parameters, limits, a record) raises a
subclass of `FieldError`: ``loc`` is the path to the field from the top of what was checked (keys
and list indices, e.g. ``("limits", "stroke_m")`` or ``("zeros", 0, 1)``), ``msg`` the problem,
and ``str(exc)`` reads ``"limits.stroke_m: must be > 0, got -1"``. Whoever reports errors by field
(the web API's 422 answers) reads ``loc`` and ``msg``; nothing needs to parse the text.
"""

from __future__ import annotations

__all__ = ["FieldError", "format_loc"]


def format_loc(loc: tuple) -> str:
    """A location as the messages write it: ``("limits", "stroke_m")`` -> ``limits.stroke_m``,
    ``("zeros", 0, 1)`` -> ``zeros[0][1]``."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += f".{part}" if out else str(part)
    return out


def _rebuild(cls, loc, msg, text):
    err = cls.__new__(cls)
    ValueError.__init__(err, text)
    err.loc, err.msg = loc, msg
    return err


class FieldError(ValueError):
    """Bad input, located: ``FieldError(loc, msg)``; ``loc`` a tuple of keys and indices (a single
    key may be given bare), ``msg`` the problem. ``FieldError(message)`` alone names no field
    (``loc == ()``)."""

    def __init__(self, loc: tuple | list | str, msg: str | None = None):
        if msg is None:
            loc, msg = (), str(loc)
        self.loc = tuple(loc) if isinstance(loc, tuple | list) else (loc,)
        self.msg = msg
        where = format_loc(self.loc)
        super().__init__(f"{where}: {msg}" if where else msg)

    def __reduce__(self):   # picklable whatever a subclass's constructor takes
        return _rebuild, (type(self), self.loc, self.msg, str(self))
