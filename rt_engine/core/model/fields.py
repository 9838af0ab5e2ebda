"""One checked path from a JSON object to a parameter dataclass's keyword arguments."""

from __future__ import annotations

from dataclasses import fields

__all__ = ["checked_kwargs"]


def checked_kwargs(cls, d, name: str, error: type[ValueError]) -> dict:
    """The keyword arguments in ``d`` for dataclass ``cls``, refusing a non-object and unknown keys.

    Parameters
    ----------
    cls : dataclass type
    d : object
        Should be a dict whose keys are field names of ``cls``.
    name : str
        The field's name in error messages (e.g. ``"law"``).
    error : FieldError subclass
        Raised at ``loc == (name,)``, naming the bad keys.
    """
    if not isinstance(d, dict):
        raise error((name,), f"must be an object, got {d!r}")
    unknown = set(d) - {f.name for f in fields(cls)}
    if unknown:
        raise error((name,), f"unknown field(s) {sorted(unknown)}")
    return d
