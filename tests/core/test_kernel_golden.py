"""The whole-run kernel gives the same rows, bit for bit, and the study the same indices as the
code before the kernel's speed-up did, for every controller on the three paper records (and with
noise, A/D and extra delay): ``data/kernel_golden.json`` was written by ``kernel_golden.py`` on
main at 2a5ffc6, before any change to ``hybrid.py``; the digests of a second host (whose
model-based rows differ in the last bits) and the checkpoints were added on that host, where
the pre-speed-up code gives them too (``kernel_golden`` docstring). On a host whose digest is
not in the file the rows are held to the checkpoints at ``CHECK_RTOL`` of each channel's peak."""

from __future__ import annotations

import json

import numpy as np
import pytest
from kernel_golden import CHECK_EVERY, CHECK_RTOL, PATH, cases, digest, rows_of, study_indices

from rt_engine.core.channels import CHANNEL_NAMES, N_CHANNELS
from rt_engine.core.hybrid import Stepper
from rt_engine.core.model.ground_motion import load_record
from rt_engine.core.params import SimulationParams

with open(PATH) as f:
    GOLDEN = json.load(f)
CASES = list(cases())

# the tracking delay is compared with a tolerance: its definition is the same but its computation
# changed (a bounded-lag direct correlation instead of a whole-signal FFT; see indices.time_delay)
DELAY_RTOL = 1e-9


def test_every_golden_entry_is_generated():
    assert sorted(GOLDEN) == sorted(k for k, *_ in CASES)


@pytest.mark.parametrize("key,record,controller,realism", CASES, ids=[c[0] for c in CASES])
def test_rows_are_bit_identical_to_before(key, record, controller, realism):
    rows = rows_of(record, controller, realism)
    if digest(rows) in GOLDEN[key]["rows_sha256"]:
        return   # bit for bit: a host whose pre-speed-up digest is on file
    assert _deviation(rows, GOLDEN[key]["checkpoints"]) <= CHECK_RTOL


def _deviation(rows: np.ndarray, cp: dict) -> float:
    """Largest deviation from the checkpoints (rows, peaks, RMS), relative to each channel's peak."""
    peak = np.maximum(np.asarray(cp["peak"]), 1e-300)
    got = np.vstack([rows[::CHECK_EVERY], rows[-1:]])
    if got.shape != np.shape(cp["rows"]):
        return np.inf
    return max(np.max(np.abs(got - cp["rows"]) / peak),
               np.max(np.abs(np.abs(rows).max(axis=0) - cp["peak"]) / peak),
               np.max(np.abs(np.sqrt(np.mean(rows ** 2, axis=0)) - cp["rms"]) / peak))


def test_the_checkpoints_tell_a_changed_kernel():
    """The fallback is not blind: rows of another controller, or these rows one step shifted,
    are far outside ``CHECK_RTOL`` of the checkpoints."""
    cp = GOLDEN["elcentro/model-qft"]["checkpoints"]
    own = rows_of("elcentro", "model-qft", None)
    assert _deviation(own, cp) <= CHECK_RTOL                    # this host's rows: on file
    assert _deviation(rows_of("elcentro", "clipped-qft", None), cp) > 1e3 * CHECK_RTOL
    assert _deviation(np.vstack([own[1:], own[-1:]]), cp) > 1e3 * CHECK_RTOL   # a step late
    nudged = own.copy()
    nudged[CHECK_EVERY, CHANNEL_NAMES.index("F")] *= 1 + 1e-6   # one force sample, 1 ppm
    assert _deviation(nudged, cp) > CHECK_RTOL


@pytest.mark.parametrize("key,record,controller,realism", CASES, ids=[c[0] for c in CASES])
def test_study_indices_are_those_of_before(key, record, controller, realism):
    got, want = study_indices(record, controller, realism), GOLDEN[key]["study_indices"]
    assert sorted(got) == sorted(want)
    # the indices on file are those of the first host's rows; another host's (its rows differ in
    # the last bits, see the rows test) are held to the same relative tolerance as its rows
    exact = digest(rows_of(record, controller, realism)) == GOLDEN[key]["rows_sha256"][0]
    for k, v in want.items():
        if k == "tracking_delay_ms" and v is not None:
            assert got[k] == pytest.approx(v, rel=DELAY_RTOL, abs=0.0), k
        elif exact or v is None:
            assert got[k] == v, k
        else:
            assert got[k] == pytest.approx(v, rel=CHECK_RTOL, abs=0.0), k


@pytest.mark.parametrize("controller", ["uncontrolled", "passive-on", "clipped-qft", "model-qft"])
def test_paced_steps_equal_the_compiled_loop_on_a_record(controller):
    p = SimulationParams(controller=controller)
    ag = load_record("northridge", 0.4).resample(p.dt)[:8001]
    a, b = Stepper(p, ag), Stepper(p, ag)
    rows = np.empty((a.n_steps, N_CHANNELS))
    a.run(rows)
    row = np.empty(N_CHANNELS)
    for k in range(b.n_steps):
        b.step(row)
        assert np.array_equal(row, rows[k]), k
