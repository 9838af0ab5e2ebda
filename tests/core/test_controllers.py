"""Controllers as data (Eq 39, Eq 50 and any gain/zeros/poles) and the voltage laws (Eq 40-49)."""

from __future__ import annotations

import json

import control
import numpy as np
import pytest

from rt_engine.core.control import paper
from rt_engine.core.control.controllers import ControllerError, ControllerTF, paper_controller
from rt_engine.core.control.laws import LawError, LawParams, clipped_voltage, model_voltage


def test_paper_controllers_are_eq39_and_eq50():
    g39 = paper_controller("clipped-qft")
    s = 1j * 2 * np.pi * 3.17
    expect39 = 7802.83 * (s + 499.12) * (s + 14.72) * (s + 0.5129) / ((s + 6.63) * (s + 5.324) * (s + 5.314))
    assert g39.to_tf()(s) == pytest.approx(expect39, rel=1e-12)
    g50 = paper_controller("model-qft")
    expect50 = 67.35 * (s**2 + 5.13 * s + 59.19) * (s**2 + 0.46 * s + 212.80) / (
        (s**2 + 7.69 * s + 59.19) * (s**2 + 11.86 * s + 212.80))
    assert g50.to_tf()(s) == pytest.approx(expect50, rel=1e-12)


@pytest.mark.parametrize("name", ["clipped-qft", "model-qft"])
def test_dict_round_trip_is_json(name):
    g = paper_controller(name)
    d = json.loads(json.dumps(g.to_dict()))
    g2 = ControllerTF.from_dict(d)
    np.testing.assert_allclose(np.sort_complex(np.array(g2.poles)), np.sort_complex(np.array(g.poles)))
    assert g2 == g


def test_complex_roots_are_encoded_as_pairs():
    d = paper_controller("model-qft").to_dict()
    assert all(isinstance(z, list) and len(z) == 2 for z in d["zeros"])


@pytest.mark.parametrize("name", ["clipped-qft", "model-qft"])
def test_transfer_function_round_trip(name):
    g = paper_controller(name)
    g2 = ControllerTF.from_tf(g.to_tf())
    s = 1j * np.array([1.0, 10.0, 100.0])
    np.testing.assert_allclose(g2.to_tf()(s), g.to_tf()(s), rtol=1e-9)


def test_from_control_tf():
    g = ControllerTF.from_tf(control.tf([2.0, 2.0], [1.0, 3.0, 2.0]))     # 2 (s+1) / ((s+1)(s+2))
    assert g.gain == 2.0 and len(g.zeros) == 1 and len(g.poles) == 2


@pytest.mark.parametrize("name, dt", [("clipped-qft", 5e-4), ("model-qft", 5e-4), ("model-qft", 2.5e-4)],
                         ids=["eq39", "eq50", "eq50-half-dt"])
def test_tustin_block_matches_continuous_response(name, dt):
    g = paper_controller(name)
    dc = g.discretise(dt, "tustin")
    for f_hz in (0.5, 1.09, 3.17, 4.74):
        w = 2 * np.pi * f_hz
        zinv = np.exp(-1j * w * dt)
        z = 1 / zinv
        hd = dc.Cd @ np.linalg.solve(z * np.eye(dc.order) - dc.Ad, dc.Bd) + dc.Dd
        assert hd == pytest.approx(g.to_tf()(1j * w), rel=2e-3)   # Tustin warping at 5 Hz, 0.5 ms


def test_discrete_step_response_reaches_dc_gain():
    g = ControllerTF(10.0, (), (-50.0,))
    y = g.discretise(1e-3, "zoh").response(np.ones(2000))
    assert y[-1] == pytest.approx(g.dcgain(), rel=1e-6) and g.dcgain() == pytest.approx(0.2)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(gain=float("nan"), zeros=(), poles=(-1.0,)), "gain"),
        (dict(gain=0.0, zeros=(), poles=(-1.0,)), "gain"),
        (dict(gain=1.0, zeros=(-1.0, -2.0), poles=(-3.0,)), "zeros"),
        (dict(gain=1.0, zeros=(), poles=(complex(-1, 2),)), "poles"),
        (dict(gain=1.0, zeros=([-1.0, 2.0, 3.0],), poles=(-1.0,)), "zeros"),
        (dict(gain=1.0, zeros=(), poles=(float("inf"),)), "poles"),
        (dict(gain="x", zeros=(), poles=()), "gain"),
    ],
    ids=["nan-gain", "zero-gain", "improper", "unpaired-complex", "bad-pair", "inf-pole", "text-gain"],
)
def test_bad_controller_names_field(kwargs, field):
    with pytest.raises(ControllerError, match=rf"^{field}"):
        ControllerTF(**kwargs)


def test_bad_discretisation():
    with pytest.raises(ControllerError, match="discretisation"):
        paper_controller("clipped-qft").discretise(5e-4, "magic")
    with pytest.raises(ControllerError, match="^dt"):
        paper_controller("clipped-qft").discretise(0.0)


def test_unknown_paper_controller():
    with pytest.raises(ControllerError, match="controller"):
        paper_controller("lqr")


# --- laws ---------------------------------------------------------------------------------
LAW = LawParams()


def _clip(gx1, f_meas, x2=0.0, v2=0.0, fb=-1):
    return clipped_voltage(gx1, x2, v2, f_meas, LAW.sc, fb, 1.0, LAW.c12, LAW.k12, paper.S_F, LAW.vmax)


def test_clipped_law_eq40():
    # f_des = SC G x1 / S_F; V = Vmax when the measured force is below the desired one, same sign.
    v, f_des = _clip(gx1=60.0 / paper.SC * 500.0, f_meas=100.0)
    assert f_des == pytest.approx(500.0) and v == 5.0
    assert _clip(gx1=60.0 / paper.SC * 500.0, f_meas=900.0)[0] == 0.0     # already above demand
    assert _clip(gx1=60.0 / paper.SC * 500.0, f_meas=-100.0)[0] == 0.0    # opposite sign
    assert _clip(gx1=60.0 / paper.SC * 500.0, f_meas=100.0, fb=1)[0] == 0.0   # flipped feedback


def test_clipped_law_coupling_terms():
    _, f_des = _clip(gx1=0.0, f_meas=1.0, x2=0.01, v2=0.1)
    assert f_des == pytest.approx((paper.C12 * 0.1 + paper.K12 * 0.01) / paper.S_F)


def test_model_law_voltage_clip():
    aa, ab = 33.27, 182.65
    args = (-1, 1.0, LAW.c12, LAW.k12, paper.S_F, 1.11, aa, ab, 5.0)
    v, f_des = model_voltage((aa + ab * 2.0), 0.1, 0.0, 0.0, *args)    # U_D = aa + 2 ab -> 2 V
    assert v == pytest.approx(2.0) and f_des == pytest.approx(1.11 * (aa + 2 * ab))
    assert model_voltage(1e6, 0.1, 0.0, 0.0, *args)[0] == 5.0
    assert model_voltage(1e6, -0.1, 0.0, 0.0, *args)[0] == 0.0            # z0 follows velocity sign


@pytest.mark.parametrize("kwargs, field", [(dict(sc=0.0), "sc"), (dict(feedback_sign=2), "feedback_sign"),
                                           (dict(vmax=float("nan")), "vmax"),
                                           (dict(coupling="yes"), "coupling")],
                         ids=["sc-zero", "sign-2", "vmax-nan", "coupling-text"])
def test_bad_law_param(kwargs, field):
    with pytest.raises(LawError, match=f"law.{field}"):
        LawParams(**kwargs)
