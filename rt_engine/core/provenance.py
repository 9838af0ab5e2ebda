"""Provenance of a run: what reproduces it, as hashes and versions (pure: no I/O, no clock).

A re-run of the same spec on the same record with the same software gives the same hashes; the
engine adds what only it can know (the git commit of its checkout) next to these.
"""

from __future__ import annotations

import hashlib
import json
from importlib.metadata import PackageNotFoundError, version

import numpy as np

__all__ = ["samples_sha256", "canonical_sha256", "library_versions", "run_provenance", "LIBRARIES"]

LIBRARIES = ("numpy", "scipy", "numba")


def samples_sha256(a) -> str:
    """sha256 (hex) of the samples as little-endian float64, row-major.

    Parameters
    ----------
    a : array_like
        The samples (any shape); converted to float64 first, so the hash is of the values used.
    """
    return hashlib.sha256(np.ascontiguousarray(a, dtype="<f8").tobytes()).hexdigest()


def _plain(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, complex):
        return [o.real, o.imag]
    raise TypeError(f"not JSON-serialisable for hashing: {type(o).__name__}")


def canonical_sha256(obj) -> str:
    """sha256 (hex) of ``obj`` as canonical JSON (sorted keys, no spaces, floats by ``repr``).

    Parameters
    ----------
    obj : dict or list
        JSON-like data (numpy scalars and arrays allowed).
    """
    text = json.dumps(obj, sort_keys=True, separators=(",", ":"), default=_plain)
    return hashlib.sha256(text.encode()).hexdigest()


def library_versions() -> dict:
    """Installed versions of the numerical libraries the core computes with (None if absent)."""
    out = {}
    for name in LIBRARIES:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = None
    return out


def run_provenance(spec: dict, accel_g, ag, snapshot: dict) -> dict:
    """The hashes that pin a prepared run down.

    Parameters
    ----------
    spec : dict
        The resolved spec (as the executor runs it).
    accel_g : array_like
        The record's samples, in g, as the run uses them (before scaling and resampling).
    ag : array_like
        The ground acceleration fed to the loop (scaled, at the loop step).
    snapshot : dict
        The parameter snapshot; its ``software`` and ``provenance`` parts are left out of the hash.

    Returns
    -------
    dict
        ``spec_sha256``, ``record_sha256``, ``ground_accel_sha256``, ``snapshot_sha256``.
    """
    core = {k: v for k, v in snapshot.items() if k not in ("software", "provenance")}
    return {"spec_sha256": canonical_sha256(spec), "record_sha256": samples_sha256(accel_g),
            "ground_accel_sha256": samples_sha256(ag), "snapshot_sha256": canonical_sha256(core)}
