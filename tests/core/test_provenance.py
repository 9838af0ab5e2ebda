"""Provenance hashes of a prepared run: equal for the same inputs, and each one moves with the
thing it pins down (and only with it)."""

from __future__ import annotations

import numpy as np
import pytest

from rt_engine.core.provenance import canonical_sha256, library_versions, samples_sha256
from rt_engine.core.spec import RigProfile, prepare_run

SPEC = {"record": "elcentro", "scale": 0.4, "controller": "clipped-qft", "duration": 0.5}


def _prov(**change) -> dict:
    return prepare_run({**SPEC, **change}, RigProfile(), reference=False).snapshot["provenance"]


def test_same_spec_same_hashes():
    assert _prov() == _prov()


@pytest.mark.parametrize("change, moved", [
    ({"scale": 0.5}, {"spec_sha256", "ground_accel_sha256", "snapshot_sha256"}),   # record samples in g kept
    ({"record": "northridge"}, {"spec_sha256", "record_sha256", "ground_accel_sha256", "snapshot_sha256"}),
    ({"controller": "passive-on"}, {"spec_sha256", "snapshot_sha256"}),
    ({"limits": {"stroke_m": 0.01}}, {"spec_sha256", "snapshot_sha256"}),
], ids=["scale", "record", "controller", "limits"])
def test_each_hash_moves_with_its_input(change, moved):
    a, b = _prov(), _prov(**change)
    assert {k for k in a if a[k] != b[k]} == moved


def test_software_versions_recorded():
    sw = prepare_run(SPEC, RigProfile(), reference=False).snapshot["software"]
    assert set(library_versions()) <= set(sw) and sw["numpy"] == np.__version__ and sw["qftlab"]


def test_hash_helpers():
    a = np.arange(6, dtype=np.float32).reshape(2, 3)
    assert samples_sha256(a) == samples_sha256(a.astype(float).tolist())   # of the float64 values
    assert samples_sha256(a) != samples_sha256(a.T)
    assert canonical_sha256({"b": 1, "a": [np.float64(0.1)]}) == canonical_sha256({"a": [0.1], "b": 1})
    assert canonical_sha256({"a": 0.1}) != canonical_sha256({"a": 0.1000000001})
