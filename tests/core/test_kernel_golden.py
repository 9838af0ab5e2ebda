"""The whole-run kernel gives the same rows, bit for bit, and the study the same indices as the
code before the kernel's speed-up did, for every controller on the three paper records (and with
noise, A/D and extra delay): ``data/kernel_golden.json`` was written by ``kernel_golden.py`` on
main at 2a5ffc6, before any change to ``hybrid.py``."""

from __future__ import annotations

import json

import numpy as np
import pytest
from kernel_golden import PATH, cases, digest, rows_of, study_indices

from rt_engine.core.channels import N_CHANNELS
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
    assert digest(rows_of(record, controller, realism)) == GOLDEN[key]["rows_sha256"]


@pytest.mark.parametrize("key,record,controller,realism", CASES, ids=[c[0] for c in CASES])
def test_study_indices_are_those_of_before(key, record, controller, realism):
    got, want = study_indices(record, controller, realism), GOLDEN[key]["study_indices"]
    assert sorted(got) == sorted(want)
    for k, v in want.items():
        if k == "tracking_delay_ms" and v is not None:
            assert got[k] == pytest.approx(v, rel=DELAY_RTOL, abs=0.0), k
        else:
            assert got[k] == v, k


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
