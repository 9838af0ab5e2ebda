"""Loop analysis: margins, stability checks, validation, results of the paper presets."""

import json

import control
import numpy as np
import pytest

from rt_engine.core.control import paper
from rt_engine.core.qft import Zpk, evaluate_design
from rt_engine.core.qft.bounds import allowed_at
from rt_engine.core.qft.plant import nichols


def test_controller_on_a_bound_has_zero_margin(ev_clipped):
    ev = ev_clipped
    f = 2                                     # 4.74 Hz: above resonance, ∠P0 ≈ -180°
    ph0, _ = nichols(np.array([ev.P0[f]]))
    a_lo, a_hi = allowed_at(ev.specs, ev.omegas[f], ev.P[f], ev.P0[f], ph0[0])
    edges = [x for x in np.concatenate([a_lo, a_hi]) if np.isfinite(x) and x > 0]
    assert edges, "expected a finite bound edge at this phase"
    for edge in edges:
        G = Zpk(edge / abs(ev.P0[f]))
        m = ev.margins(G)[f]
        assert abs(m["margin_db"]) < 1e-8
        # nudging the gain moves the margin by the same number of dB, with a sign
        m_up = ev.margins(Zpk(G.gain * 10 ** (0.5 / 20)))[f]["margin_db"]
        m_dn = ev.margins(Zpk(G.gain * 10 ** (-0.5 / 20)))[f]["margin_db"]
        assert sorted([round(m_up, 6), round(m_dn, 6)]) == [-0.5, 0.5]


def test_eq39_closed_loop_is_unstable_and_both_checks_agree():
    r = evaluate_design({"preset": "paper-clipped"})
    st = r["stability"]
    # independent reference: python-control's feedback of the nominal loop
    G = control.zpk(paper.EQ39_ZEROS, paper.EQ39_POLES, paper.EQ39_GAIN)
    P = control.tf([1], [paper.M1_SCALED, paper.C11_SCALED, paper.K11_SCALED])
    ref_unstable = np.max(control.poles(control.feedback(G * P, 1)).real) > 0
    assert ref_unstable and st["nominal"] is False
    assert st["robust"] is False and st["n_unstable_plants"] == st["n_plants_checked"] > 0
    assert st["nyquist_conclusive"] and st["checks_agree"]
    assert all(z == 2 for z in st["nyquist_unstable_poles"])
    assert r["verdict"]["ok"] is False and r["verdict"]["meets_bounds"] is True


def test_eq50_meets_specs_and_is_robustly_stable():
    r = evaluate_design({"preset": "paper-model"})
    assert r["verdict"]["ok"] is True
    assert r["stability"]["robust"] and r["stability"]["checks_agree"]
    assert r["template"]["method"] == "exact" and r["template"]["converged"]
    assert r["template"]["n_boxes"] == 2                    # z0 = ±1.11: a union of two boxes
    assert r["stability"]["zero_exclusion"] == {"ok": True, "omega_hz": None, "exact": True}
    assert r["open_loop"]["meets_specs_at_design_frequencies"] is True


def test_nyquist_detects_instability_from_sign_flip():
    # P = ±1/((s+1)(s+2)); a gain 10 destabilises the negative-gain plant (1 - 10/2 < 0 at DC)
    r = evaluate_design({"plant": {"num": ["z"], "den": [1, 3, 2]}, "params": {"z": {"values": [1, -1]}},
                         "nominal": {"z": 1}, "frequencies_hz": [0.1],
                         "specs": [{"type": "stability", "weight": 2}], "controller": {"gain": 10}})
    st = r["stability"]
    assert st["unstable_plants"] == [1] and st["nyquist_unstable_poles"] == [0, 1] and st["checks_agree"]


def test_integrator_loop_stability():
    # G = k/s, P = 1/(s+1): stable for all k > 0 (1 + k/(s(s+1)))
    base = {"plant": {"num": [1], "den": [1, 1]}, "frequencies_hz": [0.1],
            "specs": [{"type": "stability", "weight": 1.5}]}
    r = evaluate_design({**base, "controller": {"gain": 3, "poles": [0]}})
    assert r["stability"]["robust"] and r["stability"]["nyquist_unstable_poles"] == [0]
    # P = 1/(s+1)², G = k/s: unstable for k > 2
    r = evaluate_design({**base, "plant": {"num": [1], "den": [1, 2, 1]},
                         "controller": {"gain": 5, "poles": [0]}})
    assert r["stability"]["robust"] is False and r["stability"]["nyquist_unstable_poles"] == [2]


def test_result_is_json_and_compact(ev_clipped):
    r = evaluate_design({"preset": "paper-model"})
    text = json.dumps(r, allow_nan=False)
    assert len(text) < 400_000
    assert len(r["loop"]["f_hz"]) <= 310
    assert len(r["bounds"]) == 3 and len(r["bounds"][0]["combined"]) == 361
    assert set(r["bounds"][0]["specs"]) == {"W1 robust stability", "W3 input disturbance"}


def test_validation_worst_case_matches_direct_evaluation(ev_model):
    G = Zpk(paper.EQ50_GAIN, paper.EQ50_ZEROS, paper.EQ50_POLES)
    val = ev_model.validation(G)
    L = ev_model.Pd * G.response(ev_model.dense)[:, None]
    T = np.abs(L / (1 + L))
    np.testing.assert_allclose(val[0]["worst_db"], 20 * np.log10(T.max(axis=1)))
    assert val[0]["margin_db"] == pytest.approx(np.min(20 * np.log10(2.0 / T.max(axis=1))))


def test_controller_tf_roundtrip():
    G = Zpk(paper.EQ50_GAIN, paper.EQ50_ZEROS, paper.EQ50_POLES)
    tf = G.to_tf()
    assert isinstance(tf, control.TransferFunction)
    G2 = Zpk.from_tf(tf)
    w = np.logspace(-1, 3, 50)
    np.testing.assert_allclose(G2.response(w), G.response(w), rtol=1e-9)
    np.testing.assert_allclose(np.asarray(tf(1j * w)).ravel(), G.response(w), rtol=1e-9)
