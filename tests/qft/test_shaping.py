"""Interactive loop-shaping edits: each op changes L0 as stated; remove restores; bad edits name the field."""

import numpy as np
import pytest

from rt_engine.core.control import paper
from rt_engine.core.qft import Zpk, evaluate_design
from rt_engine.core.qft.shaping import (
    add_complex_pair,
    add_lead_lag,
    add_notch,
    add_real_pole,
    add_real_zero,
    apply_edit,
    elements_of,
    move,
    remove,
    scale_gain,
    set_gain,
)

G39 = Zpk(paper.EQ39_GAIN, paper.EQ39_ZEROS, paper.EQ39_POLES)
W = np.logspace(-2, 3, 200)


def ratio(Ga, Gb, w=W):
    return Ga.response(w) / Gb.response(w)


def same_controller(Ga, Gb):
    np.testing.assert_allclose(Ga.response(W), Gb.response(W), rtol=1e-12)
    np.testing.assert_allclose(np.sort_complex(Ga.poles), np.sort_complex(Gb.poles), rtol=1e-12)
    np.testing.assert_allclose(np.sort_complex(Ga.zeros), np.sort_complex(Gb.zeros), rtol=1e-12)


def test_decomposition_gives_stable_ids():
    ids = [e["id"] for e in elements_of(G39)]
    assert ids == ["p1", "p2", "p3", "z1", "z2", "z3"]
    G = remove(add_real_pole(G39, -3.0), "p2")
    assert [e["id"] for e in elements_of(G)] == ["p1", "p3", "z1", "z2", "z3", "p4"]
    assert elements_of(G)[-1]["p"] == -3.0


@pytest.mark.parametrize("phase", [30.0, -25.0, 60.0, -70.0])
def test_lead_lag_gives_stated_phase_at_center(phase):
    w0 = 10.0
    G = add_lead_lag(G39, w0, phase)
    r = ratio(G, G39, np.array([w0 * 0.9, w0, w0 * 1.1]))
    ph = np.degrees(np.angle(r))
    assert abs(ph[1] - phase) < 0.1
    assert abs(ph[1]) > abs(ph[0]) and abs(ph[1]) > abs(ph[2])        # extremal at w_center
    assert abs(ratio(G, G39, np.array([1e-6]))[0] - 1) < 1e-5          # unit DC gain
    same_controller(remove(G, "ll1"), G39)


def test_notch_gives_stated_depth_at_wn():
    G = add_notch(G39, 20.0, 15.0, 0.4)
    r = ratio(G, G39, np.array([20.0, 1e-4, 1e5]))
    assert 20 * np.log10(abs(r[0])) == pytest.approx(-15.0, abs=1e-9)
    assert abs(np.angle(r[0])) < 1e-9
    assert abs(r[1] - 1) < 1e-5 and abs(r[2] - 1) < 1e-3
    assert np.all(20 * np.log10(np.abs(ratio(G, G39))) <= 1e-9)        # attenuates everywhere
    same_controller(remove(G, "n1"), G39)


def test_poles_zeros_pairs_and_gain():
    G = add_real_pole(G39, -50.0)
    r = ratio(G, G39, np.array([50.0, 1e-5]))
    assert 20 * np.log10(abs(r[0])) == pytest.approx(-3.0103, abs=1e-3)
    assert np.degrees(np.angle(r[0])) == pytest.approx(-45.0)
    assert abs(r[1] - 1) < 1e-6
    G = add_real_zero(G, -2.0)
    assert np.degrees(np.angle(ratio(G, G39, np.array([2.0]))[0])) == pytest.approx(
        45.0 - np.degrees(np.arctan(2 / 50)))
    Gc = add_complex_pair(G39, "pole", 30.0, 0.1)
    rc = ratio(Gc, G39, np.array([30.0]))[0]
    assert abs(rc) == pytest.approx(1 / (2 * 0.1)) and np.degrees(np.angle(rc)) == pytest.approx(-90.0)
    base = add_real_pole(add_real_pole(G39, -1e4), -2e4)
    Gz = add_complex_pair(base, "zero", 30.0, 0.1)
    assert abs(ratio(Gz, base, np.array([30.0]))[0]) == pytest.approx(0.2)
    same_controller(remove(Gc, "cp1"), G39)
    assert set_gain(G39, 3.0).gain == 3.0
    assert abs(ratio(scale_gain(G39, 6.0), G39)[0]) == pytest.approx(10 ** 0.3)


def test_move_keeps_id_place_and_dc_gain():
    G = add_lead_lag(G39, 10.0, 30.0)
    G2 = move(G, "ll1", {"w": 20.0})
    el = [e for e in elements_of(G2) if e["id"] == "ll1"][0]
    assert el == {"id": "ll1", "kind": "lead_lag", "w": 20.0, "phase_deg": 30.0}
    assert np.degrees(np.angle(ratio(G2, G39, np.array([20.0]))[0])) == pytest.approx(30.0)
    assert abs(G2.response([1e-7])[0] / G39.response([1e-7])[0] - 1) < 1e-5
    G3 = move(G39, "p2", -7.0)
    assert [e["id"] for e in elements_of(G3)] == [e["id"] for e in elements_of(G39)]
    assert -7.0 in G3.poles.real and -5.324 not in G3.poles.real
    assert G3.response([0.0])[0] == pytest.approx(G39.response([0.0])[0])
    same_controller(move(G3, "p2", -5.324), G39)


def test_apply_edit_json_roundtrip_and_remove_restores():
    c0 = G39.to_json()
    c1 = apply_edit(c0, {"op": "add_lead_lag", "w": 10, "phase_deg": 30})
    assert [e["id"] for e in c1["elements"]][-1] == "ll1"
    c2 = apply_edit(c1, {"op": "move", "id": "ll1", "phase_deg": 40})
    c3 = apply_edit(c2, {"op": "remove", "id": "ll1"})
    same_controller(Zpk.from_json(c3), G39)
    with pytest.raises(ValueError, match=r"^controller.elements: do not match controller.poles"):
        Zpk.from_json({**c1, "poles": c1["poles"][:-1] + [-1.0]})


@pytest.mark.parametrize("edit, field", [
    ({"op": "spin"}, r"edits\[0\].op: unknown op"),
    ({"op": "add_complex_pair", "kind": "pole", "wn": 0, "zeta": 0.5}, r"edits\[0\].wn"),
    ({"op": "add_complex_pair", "kind": "pole", "wn": 3, "zeta": 0}, r"edits\[0\].zeta"),
    ({"op": "add_complex_pair", "kind": "pole", "wn": 3, "zeta": 1.2}, r"edits\[0\].zeta"),
    ({"op": "add_complex_pair", "kind": "both", "wn": 3, "zeta": 0.5}, r"edits\[0\].kind"),
    ({"op": "add_notch", "wn": -3, "depth_db": 10, "width": 0.5}, r"edits\[0\].wn"),
    ({"op": "add_notch", "wn": 3, "depth_db": -1, "width": 0.5}, r"edits\[0\].depth_db"),
    ({"op": "add_lead_lag", "w": 3, "phase_deg": 95}, r"edits\[0\].phase_deg"),
    ({"op": "add_lead_lag", "w": 3}, r"edits\[0\].phase_deg: missing"),
    ({"op": "remove", "id": "p9"}, r"edits\[0\].id: unknown element id 'p9'"),
    ({"op": "move", "id": "z1", "value": {"wn": 3}}, r"edits\[0\].wn: not a parameter"),
    ({"op": "add_real_zero", "z": -1}, r"edits\[0\].op: improper result"),
    ({"op": "remove", "id": "p1"}, r"edits\[0\].op: improper result"),
    ({"op": "set_gain", "gain": "big"}, r"edits\[0\].gain"),
])
def test_bad_edits_name_the_field(edit, field):
    with pytest.raises(ValueError, match=rf"^{field}"):
        evaluate_design({"preset": "paper-clipped", "edits": [edit]})


def test_evaluate_design_applies_edits_in_order():
    edits = [{"op": "add_real_pole", "p": -400}, {"op": "add_real_zero", "z": -40},
             {"op": "add_notch", "wn": 30, "depth_db": 6, "width": 0.5}, {"op": "remove", "id": "z9"}]
    with pytest.raises(ValueError, match=r"^edits\[3\].id"):
        evaluate_design({"preset": "paper-clipped", "edits": edits})
    edits[-1] = {"op": "scale_gain", "db": -6}
    r = evaluate_design({"preset": "paper-clipped", "edits": edits})
    ids = [e["id"] for e in r["controller"]["elements"]]
    assert ids[-3:] == ["p4", "z4", "n1"]
    direct = evaluate_design({"preset": "paper-clipped", "controller": {
        k: r["controller"][k] for k in ("gain", "zeros", "poles")}})
    assert direct["design_points"] == r["design_points"]
    base = evaluate_design({"preset": "paper-clipped"})
    dmag = [a["mag_db"] - b["mag_db"] for a, b in zip(r["design_points"], base["design_points"], strict=True)]
    G = Zpk(1.0)
    for e in edits:
        G = Zpk.from_json(apply_edit(G.to_json(), e))
    expect = 20 * np.log10(np.abs(G.response(2 * np.pi * np.array(r["frequencies_hz"]))))
    np.testing.assert_allclose(dmag, expect, atol=2e-3)
    with pytest.raises(ValueError, match=r"^edits: need a controller"):
        evaluate_design({"preset": "paper-clipped", "controller": None, "edits": edits})
