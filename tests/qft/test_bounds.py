"""Closed-form bounds against brute force, textbook cases, the numba kernel against numpy."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from qft_brute import assert_bounds_match

from rt_engine.core.qft.bounds import compute_bounds, phase_grid
from rt_engine.core.qft.design import evaluator_for, parse_description
from rt_engine.core.qft.specs import parse_spec

ELL = np.logspace(-5, 5, 3001)


@pytest.mark.parametrize("name", ["ev_clipped_grid", "ev_model_grid"], ids=["paper-clipped", "paper-model"])
def test_preset_bounds_equal_brute_force_at_every_phase(name, request):
    ev = request.getfixturevalue(name)
    for f, omega in enumerate(ev.omegas):
        for spec_set, (a_lo, a_hi) in [(ev.specs, ev.bounds[f]["combined"])] + [
                ([s], b) for s, b in zip(ev.specs, ev.bounds[f]["specs"], strict=True)]:
            for q, psi in enumerate(ev.phase_deg):
                assert_bounds_match(spec_set, omega, ev.P[f], ev.P0[f], psi, a_lo[q], a_hi[q], ELL)


def test_pure_gain_plant_gives_the_m_circle():
    d = parse_description({"plant": {"num": [1], "den": [1]}, "frequencies_hz": [1.0],
                           "specs": [{"type": "stability", "weight": 2.0}]})
    ev_b = compute_bounds(d.specs, d.omegas, d.plant.response(d.omegas), d.plant.nominal_response(d.omegas),
                          phase_grid(1.0))
    a_lo, a_hi = ev_b[0]["combined"]
    psi = np.radians(phase_grid(1.0))
    M = 2.0
    # M-circle |L/(1+L)| = M: centre -M²/(M²-1), radius M/(M²-1); along a ray at angle psi the
    # boundary magnitudes are the roots of ℓ² (1 - 1/M²) ... i.e. of (M²-1)ℓ² + 2M² cosψ ℓ + M² = 0
    for q, p in enumerate(psi):
        roots = np.roots([M * M - 1, 2 * M * M * np.cos(p), M * M])
        real = np.sort(roots[np.abs(roots.imag) < 1e-9].real)
        real = real[real > 0]
        row = [(lo, hi) for lo, hi in zip(a_lo[q], a_hi[q], strict=True) if not np.isnan(lo)]
        if real.size == 2 and real[1] - real[0] > 1e-9:
            assert len(row) == 2
            assert row[0][0] == 0 and np.isclose(row[0][1], real[0], rtol=1e-9)
            assert np.isclose(row[1][0], real[1], rtol=1e-9) and row[1][1] == np.inf
        else:
            assert row == [(0.0, np.inf)]
    # at -180 deg the forbidden segment is |L| in (M/(M+1), M/(M-1)) = (2/3, 2)
    q = int(np.argmin(np.abs(phase_grid(1.0) + 180)))
    assert np.isclose(a_hi[q][0], 2 / 3) and np.isclose(a_lo[q][1], 2.0)


def test_infeasible_phases_are_reported():
    # sensitivity ≤ 0.5 needs |1+L| ≥ 2; with effort ≤ 0.1 and |P| = 1 (|G| small) impossible
    d = parse_description({"plant": {"num": [1], "den": [1]}, "frequencies_hz": [1.0],
                           "specs": [{"type": "sensitivity", "weight": 0.5},
                                     {"type": "control_effort", "weight": 0.1}]})
    b = compute_bounds(d.specs, d.omegas, d.plant.response(d.omegas), d.plant.nominal_response(d.omegas),
                       phase_grid(1.0))
    assert np.all(np.isnan(b[0]["combined"][0]))


@pytest.mark.parametrize("method", ["numpy", "numba"])
def test_numba_kernel_equals_numpy(ev_model, method):
    kw = {"subsets": ev_model.subsets}
    b = compute_bounds(ev_model.specs, ev_model.omegas, ev_model.P, ev_model.P0, ev_model.phase_deg,
                       method=method, **kw)
    ref = compute_bounds(ev_model.specs, ev_model.omegas, ev_model.P, ev_model.P0, ev_model.phase_deg,
                         method="numpy", **kw)
    for f in range(len(b)):
        for got, exp in zip([b[f]["combined"]] + b[f]["specs"], [ref[f]["combined"]] + ref[f]["specs"],
                            strict=True):
            np.testing.assert_allclose(got[0], exp[0], rtol=1e-9)
            np.testing.assert_allclose(got[1], exp[1], rtol=1e-9)


spec_types = st.sampled_from(["stability", "sensitivity", "input_disturbance", "control_effort", "noise"])


@settings(max_examples=25, deadline=None)
@given(k=st.floats(0.1, 10), a_lo=st.floats(0.2, 2), spread=st.floats(1.0, 4.0), w=st.floats(0.3, 3.0),
       typ=spec_types, typ2=spec_types, w2=st.floats(0.3, 3.0), freq=st.floats(0.05, 3.0),
       method=st.sampled_from(["numpy", "numba"]))
def test_random_plants_and_weights_match_brute_force(k, a_lo, spread, w, typ, typ2, w2, freq, method):
    d = parse_description({
        "plant": {"num": ["k"], "den": [1, "a", "b"]},
        "params": {"k": {"interval": [k, 2 * k], "n": 3}, "a": {"interval": [a_lo, a_lo * spread], "n": 3},
                   "b": {"values": [0.5, 2.0]}},
        "frequencies_hz": [freq], "specs": [{"type": typ, "weight": w, "name": "s1"},
                                            {"type": typ2, "weight": w2, "name": "s2"}]})
    P, P0 = d.plant.response(d.omegas), d.plant.nominal_response(d.omegas)
    psi = phase_grid(5.0)
    b = compute_bounds(d.specs, d.omegas, P, P0, psi, method=method)
    for q in range(0, psi.size, 4):
        a, h = b[0]["combined"][0][q], b[0]["combined"][1][q]
        assert_bounds_match(d.specs, d.omegas[0], P[0], P0[0], psi[q], a, h, ELL)


@settings(max_examples=10, deadline=None)
@given(lower=st.floats(0.3, 0.9), ratio=st.floats(1.05, 3.0), freq=st.floats(0.1, 2.0))
def test_tracking_bound_matches_brute_force(lower, ratio, freq):
    d = parse_description({
        "plant": {"num": ["k"], "den": [1, "a", 0]},
        "params": {"k": {"interval": [1, 4], "n": 3}, "a": {"interval": [1, 3], "n": 2}},
        "frequencies_hz": [freq], "specs": [{"type": "tracking", "lower": lower, "upper": lower * ratio}]})
    P, P0 = d.plant.response(d.omegas), d.plant.nominal_response(d.omegas)
    psi = phase_grid(10.0)
    b = compute_bounds(d.specs, d.omegas, P, P0, psi)
    for q in range(psi.size):
        assert_bounds_match(d.specs, d.omegas[0], P[0], P0[0], psi[q], b[0]["combined"][0][q],
                            b[0]["combined"][1][q], ELL)


def test_spec_aliases_and_errors():
    assert parse_spec({"type": "W1", "weight": 2}, 0).type == "stability"
    with pytest.raises(ValueError, match=r"specs\[0\].type: unknown spec type 'bogus'"):
        parse_spec({"type": "bogus", "weight": 1}, 0)
    with pytest.raises(ValueError, match=r"specs\[1\].weight: weight must be positive"):
        parse_spec({"type": "stability", "weight": -1}, 1)
    with pytest.raises(ValueError, match=r"specs\[0\].weight.table"):
        parse_spec({"type": "stability", "weight": {"table": [[1, 0]]}}, 0)


@pytest.mark.parametrize("name", ["vibration-clipped", "vibration-model"])
def test_numba_kernel_equals_numpy_with_origin_discs_pruned(name):
    # the vibration presets' reduction spec (|1/(1+L)| ≤ 0.5 per plant) forbids a disc containing
    # the origin: the kernel drops the points another point dominates and walks the rest by a
    # bound; the numpy reference solves every point at every phase
    from rt_engine.core.qft.bounds import _bounds_numba, _bounds_numpy, relative_template

    ev = evaluator_for(parse_description({"preset": name}))
    psi = np.radians(ev.phase_deg)
    for f, omega in enumerate(ev.omegas):
        r, dth = relative_template(ev.P[f][ev.subsets[f]], ev.P0[f])
        got = _bounds_numba(ev.specs, omega, psi, r, dth, abs(ev.P0[f]))
        exp = _bounds_numpy(ev.specs, omega, psi, r, dth, abs(ev.P0[f]))
        for g, e in zip([got[0]] + got[1], [exp[0]] + exp[1], strict=True):
            np.testing.assert_allclose(g[0], e[0], rtol=1e-9)
            np.testing.assert_allclose(g[1], e[1], rtol=1e-9)
