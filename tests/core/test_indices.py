"""Indices J1-J6 (paper Table 1, MODEL.md "Indices") and the tracking indices on synthetic
signals whose answers are known in closed form."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from core_rows import make_rows

from rt_engine.core.indices import (
    BUILDING_WEIGHT_N,
    INDEX_KEYS,
    compute_indices,
    reference_values,
    time_delay,
    tracking_indices,
)

DT = 5e-4
N = 8001            # 4 s
W = 2 * math.pi * 2.0


def sine(amp, f=2.0, phase=0.0):
    return lambda t: amp * np.sin(2 * math.pi * f * t + phase)


class P:                                   # a stand-in for SimulationParams (only .controller used)
    def __init__(self, controller):
        self.controller = controller


@pytest.fixture
def reference():
    return make_rows(N, DT, a1=sine(2.0), a2=sine(3.0), a3=sine(4.0), x1=sine(0.05))


def test_reference_values(reference):
    ref = reference_values(reference)
    assert ref["uncontrolled_peak_acc"] == pytest.approx(4.0, rel=1e-6)
    assert ref["uncontrolled_rms_acc"] == pytest.approx(4.0 / math.sqrt(2), rel=1e-3)


def test_j1_to_j6_known_values(reference):
    delay = 0.004
    run = make_rows(N, DT, a1=sine(1.5), a2=sine(1.0), a3=sine(2.0, f=4.0), x1=sine(0.02),
                    F=sine(60 * 500.0), f_d=sine(500.0), xp_des=sine(0.01),
                    xp=lambda t: 0.01 * np.sin(W * (t - delay)))
    idx = compute_indices(run, reference, P("clipped-qft"))
    assert set(idx) == set(INDEX_KEYS)
    assert idx["J1"] == pytest.approx(2.0 / 4.0, rel=1e-5)
    assert idx["J2"] == pytest.approx(2.0 / 4.0, rel=1e-3)            # RMS ratio of the sines
    assert idx["J3"] == pytest.approx(2.0, rel=1e-5)                  # 0.02 m = 2 cm
    assert idx["J4"] == pytest.approx(1.5, rel=1e-5)
    assert idx["J5"] == pytest.approx(30000.0 / BUILDING_WEIGHT_N, rel=1e-5)
    assert BUILDING_WEIGHT_N == pytest.approx(3 * 20253 * 9.80665)
    assert idx["J6"] == pytest.approx(500 / math.sqrt(2), rel=1e-3)
    assert idx["tracking_delay_ms"] == pytest.approx(4.0, abs=0.01)
    # |sin(wt - w tau) - sin(wt)| = 2 |sin(w tau / 2)| in peak and RMS ratio alike
    expected = 100 * 2 * abs(math.sin(W * delay / 2))
    assert idx["tracking_rms_pct"] == pytest.approx(expected, rel=2e-3)
    assert idx["tracking_peak_pct"] == pytest.approx(expected, rel=2e-3)
    assert idx["uncontrolled_peak_acc"] == pytest.approx(4.0, rel=1e-6)
    # the reference may be given as the reference_values dict: same answer
    assert compute_indices(run, reference_values(reference), P("clipped-qft")) == idx


def test_signs_do_not_matter(reference):
    run = make_rows(N, DT, a3=lambda t: -5.0 * (t == t[100]), x1=lambda t: -0.03 * (t > 1))
    idx = compute_indices(run, reference, weight_n=1.0)
    assert idx["J1"] == pytest.approx(5.0 / 4.0) and idx["J3"] == pytest.approx(3.0)
    assert idx["J4"] == 0.0 and idx["J5"] == 0.0


def test_subsample_delay_by_parabolic_interpolation():
    t = np.arange(20001) * DT
    for tau in (0.0, 0.00013, 0.0021, 0.0137, -0.003):
        d = np.sin(2 * math.pi * 1.3 * t) + 0.4 * np.sin(2 * math.pi * 3.7 * t)
        m = np.sin(2 * math.pi * 1.3 * (t - tau)) + 0.4 * np.sin(2 * math.pi * 3.7 * (t - tau))
        got = time_delay(d, m, DT)
        assert got == pytest.approx(tau, abs=0.05 * DT), tau      # far below one sample (0.5 ms)


def test_delay_of_broadband_signal_is_exact_integer_shift():
    rng = np.random.default_rng(1)
    d = np.convolve(rng.standard_normal(6000), np.ones(20) / 20, mode="same")
    m = np.concatenate([np.zeros(7), d[:-7]])
    assert time_delay(d, m, DT) == pytest.approx(7 * DT, abs=0.1 * DT)


def test_perfect_tracking_and_scaled_error():
    xp = sine(0.01)(np.arange(N) * DT)
    perfect = tracking_indices(xp, xp, DT)
    assert perfect["tracking_delay_ms"] == pytest.approx(0.0, abs=1e-6)
    assert perfect["tracking_rms_pct"] == 0.0 and perfect["tracking_peak_pct"] == 0.0
    over = tracking_indices(xp, 1.1 * xp, DT)                    # 10 % amplitude error
    assert over["tracking_rms_pct"] == pytest.approx(10.0)
    assert over["tracking_peak_pct"] == pytest.approx(10.0)


def test_uncontrolled_run_has_zero_damper_indices_and_no_tracking(reference):
    run = make_rows(N, DT, a1=sine(2.0), a2=sine(3.0), a3=sine(4.0), xp_des=sine(0.01), F=sine(7.0),
                    f_d=sine(1.0))
    own = compute_indices(run, None, P("uncontrolled"))
    assert own["J1"] == pytest.approx(1.0) and own["J2"] == pytest.approx(1.0)
    assert own["J5"] == 0.0 and own["J6"] == 0.0
    assert own["tracking_delay_ms"] is None and own["tracking_rms_pct"] is None
    text = json.dumps(own, allow_nan=False)                       # clean JSON: null, not NaN
    assert '"tracking_peak_pct": null' in text
    assert compute_indices(run, None, {"controller": "uncontrolled"}) == own


def test_no_reference_gives_none_and_undefined_tracking():
    run = make_rows(N, DT, a1=sine(1.0), xp_des=0.0, xp=sine(0.001))
    idx = compute_indices(run, None, P("passive-on"))
    assert idx["J1"] is None and idx["J2"] is None and idx["uncontrolled_rms_acc"] is None
    assert idx["tracking_rms_pct"] is None                        # desired identically zero
    nan = make_rows(N, DT, xp_des=sine(0.01), xp=np.nan)
    assert tracking_indices(nan[:, 11], nan[:, 13], DT)["tracking_delay_ms"] is None


@pytest.mark.parametrize("bad", [np.zeros((10, 3)), np.zeros(21), np.zeros((1, 21))],
                         ids=["cols", "1d", "1row"])
def test_bad_shapes(bad):
    with pytest.raises(ValueError, match="signals: expected an"):
        compute_indices(bad)
    with pytest.raises(ValueError, match="dt must be"):
        time_delay(np.ones(5), np.ones(5), 0.0)


def test_j5_uses_the_params_building_weight(reference):
    from rt_engine.core.params import SimulationParams

    run = make_rows(N, DT, F=sine(6000.0))
    p = SimulationParams(controller="passive-on")
    assert compute_indices(run, reference, p)["J5"] == pytest.approx(6000.0 / p.building().weight, rel=1e-6)
    assert p.building().weight == pytest.approx(BUILDING_WEIGHT_N)
    assert compute_indices(run, reference, p, weight_n=1000.0)["J5"] == pytest.approx(6.0, rel=1e-6)
