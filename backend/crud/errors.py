"""Errors of the data layer, turned into HTTP answers by backend.main (ValueError subclasses)."""

from __future__ import annotations

__all__ = ["CrudError", "NotFound", "Conflict", "Invalid", "Forbidden"]


class CrudError(ValueError):
    status = 400


class NotFound(CrudError):
    status = 404


class Conflict(CrudError):
    status = 409


class Forbidden(CrudError):
    status = 403


class Invalid(CrudError):
    """Bad input found beyond the schema (e.g. an unknown record): 422 with the field's ``loc``."""

    status = 422

    def __init__(self, loc: tuple | list | str, msg: str):
        self.loc = tuple(loc) if isinstance(loc, list | tuple) else tuple(str(loc).split("."))
        self.msg = msg
        super().__init__(f"{'.'.join(map(str, self.loc))}: {msg}")

    @classmethod
    def of(cls, exc, prefix: tuple = ("body",)) -> Invalid:
        """A core error (``rt_engine.core.errors.FieldError``: ``loc`` and ``msg`` as data) at
        ``prefix + exc.loc``."""
        return cls((*prefix, *exc.loc), exc.msg)
