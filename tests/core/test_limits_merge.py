"""The one merge of limits (``rt_engine.core.safety.tightest_limits``) and the limit keys' data."""

from __future__ import annotations

from dataclasses import fields

import numpy as np
import pytest

from rt_engine.core.channels import N_CHANNELS
from rt_engine.core.safety import LIMIT_KEYS, PEAK_KEYS, Limits, envelope_peaks, tightest_limits


@pytest.mark.parametrize("parts, want", [
    (({"stroke_m": 0.01}, {"stroke_m": 0.008}), {"stroke_m": 0.008}),
    (({"force_n": 2000}, {"force_n": 2500}), {"force_n": 2000}),
    (({"voltage_min": 0.2}, {"voltage_min": 0.5}), {"voltage_min": 0.5}),      # a lower bound: higher
    (({"voltage_min": 0.5}, {"voltage_min": 0.2}), {"voltage_min": 0.5}),
    (({"drift_m": 0.05}, {"force_n": 1000}), {"drift_m": 0.05, "force_n": 1000}),  # one side only
    (({"stroke_m": 0.01}, None, {}), {"stroke_m": 0.01}),
    (({"stroke_m": 0.01, "force_n": 3000}, {"force_n": 800}, {"stroke_m": 0.02, "force_n": 900}),
     {"stroke_m": 0.01, "force_n": 800}),                                      # any number of them
    ((), {}),
], ids=["stroke", "force", "vmin-up", "vmin-keep", "disjoint", "none", "three", "nothing"])
def test_tightest_limits_key_by_key(parts, want):
    assert tightest_limits(*parts) == want


def test_order_does_not_matter_and_inputs_are_not_changed():
    a, b = {"stroke_m": 0.01, "voltage_min": 0.1}, {"stroke_m": 0.005, "voltage_min": 0.3, "force_n": 9}
    assert tightest_limits(a, b) == tightest_limits(b, a)
    assert a == {"stroke_m": 0.01, "voltage_min": 0.1}


def test_limit_keys_are_the_limits_fields_and_peak_keys_the_envelope_peaks():
    assert [k.key for k in LIMIT_KEYS] == [f.name for f in fields(Limits)]
    assert {k.key for k in LIMIT_KEYS if k.lower} == {"voltage_min"}
    assert set(PEAK_KEYS) == set(envelope_peaks(np.zeros((3, N_CHANNELS))))
    assert all(k.unit and k.label for k in LIMIT_KEYS)
