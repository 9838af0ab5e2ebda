"""The vibration presets: feedback is needed, the automatic loop shaper designs a controller, and
that controller is re-checked independently (python-control, a dense parameter box, a dense
frequency grid — nothing of the toolbox's own)."""

import itertools
import time

import control
import numpy as np
import pytest

from rt_engine.core.model.ground_motion import load_record
from rt_engine.core.qft import evaluate_design
from rt_engine.core.qft.presets import DESIGN_GROUND_ACC, W_EFFORT, preset


def _table(weight, f_hz):
    tab = np.asarray(weight["table"], float)
    return 10 ** np.interp(np.log10(f_hz), np.log10(tab[:, 0]), np.log10(tab[:, 1]))


def _box(desc, n=13):
    """Every combination of n points per interval parameter (fixed values as given)."""
    names, axes = [], []
    for k, v in desc["params"].items():
        names.append(k)
        axes.append(np.linspace(*v["interval"], n) if isinstance(v, dict) and "interval" in v else [v])
    return [dict(zip(names, c, strict=True)) for c in itertools.product(*axes)]


def _coeff(expr, vals):
    return float(eval(expr, {}, dict(vals))) if isinstance(expr, str) else float(expr)  # noqa: S307


def independent_check(desc, controller, n=13):
    """Worst margins (dB, > 0 is met) of every spec over a dense box and frequency grid, and
    whether every closed loop of the box is stable — with python-control only."""
    def roots(rs):
        return [complex(*r) if isinstance(r, list) else r for r in rs]
    G = control.zpk(roots(controller["zeros"]), roots(controller["poles"]), controller["gain"])
    f = np.logspace(-2, 2.7, 1500)
    w = 2 * np.pi * f
    Gw = np.asarray(G(1j * w)).ravel()
    worst = {s["name"]: np.inf for s in desc["specs"]}
    max_pole = -np.inf
    for vals in _box(desc, n):
        num = [_coeff(c, vals) for c in desc["plant"]["num"]]
        den = [_coeff(c, vals) for c in desc["plant"]["den"]]
        P = control.tf(num, den)
        max_pole = max(max_pole, float(np.max(control.poles(control.feedback(G * P, 1)).real)))
        Pw = np.asarray(P(1j * w)).ravel()
        L = Pw * Gw
        for s in desc["specs"]:
            if s["type"] == "relative_disturbance":
                v, lim = np.abs(1 / (1 + L)), _table(s["weight"], f)
            else:                                   # stability, input_effort: |L/(1+L)|
                v, lim = np.abs(L / (1 + L)), s["weight"]
            worst[s["name"]] = min(worst[s["name"]], float(np.min(20 * np.log10(lim / v))))
    return worst, max_pole


def test_the_design_ground_acceleration_is_the_records_largest_pga():
    pga = max(float(np.abs(load_record(r, 0.4).resample(0.005, None)).max())
              for r in ("elcentro", "lomaprieta", "northridge"))
    assert pga == pytest.approx(DESIGN_GROUND_ACC, abs=5e-4)
    assert W_EFFORT == pytest.approx(1390 * 60 / (20253 * pga), rel=1e-3)


@pytest.mark.parametrize("name", ["vibration-clipped", "vibration-model"])
def test_vibration_presets_need_feedback(name):
    r = evaluate_design({"preset": name, "controller": None})
    assert r["open_loop"]["meets_specs"] is False
    assert "Feedback is needed" in r["notes"][-1] and "reduction at the modes" in r["notes"][-1]
    assert r["template"]["converged"] and r["template"]["value_set"] == "exact (affine coefficients)"


@pytest.mark.parametrize("name", ["vibration-clipped", "vibration-model"])
def test_autoshape_designs_a_controller_that_an_independent_check_accepts(name):
    t = time.monotonic()
    r = evaluate_design({"preset": name, "auto": True}, clock=time.monotonic)
    elapsed = time.monotonic() - t
    a = r["auto"]
    assert a["recheck"]["ok"] and not a["trivial"] and a["hf_gain"] > 0, a["message"]
    assert r["verdict"]["ok"], r["verdict"]["summary"]
    assert r["stability"]["robust"] and r["stability"]["zero_exclusion"]["ok"]
    assert elapsed < 15            # the benchmark measures ≤ 5 s; generous here (shared machine)
    worst, max_pole = independent_check(preset(name), r["controller"])
    assert max_pole < 0, max_pole
    # met on a grid neither the design nor its re-check used, within 0.1 dB (finite grids)
    assert all(m > -0.1 for m in worst.values()), worst


def test_an_infeasible_spec_names_the_bounds_and_the_frequency():
    # a damper with a third of the capacity (|T| ≤ 0.4) cannot give 6 dB of reduction (|S| ≤ 0.5):
    # |1 + L| ≥ 2 and |L| ≤ 0.4·|1 + L| contradict (|1 + L| ≤ 1 + |L| ≤ 1 + 0.4·|1 + L| < 2)
    desc = preset("vibration-clipped")
    desc["specs"][2]["weight"] = 0.4
    r = evaluate_design({**desc, "auto": True}, clock=time.monotonic)
    msg = r["auto"]["message"]
    assert msg.startswith("the specs are infeasible: no |L0| at any phase meets "
                          "reduction at the modes with damper force capacity at 1.09 Hz"), msg
    assert all(f"at {f:g} Hz" in msg for f in (1.09, 3.17, 3.52, 4.74))
    assert r["verdict"]["ok"] is False


def test_paper_presets_say_why_no_controller_is_needed_and_why_eq39_is_unstable():
    r = evaluate_design({"preset": "paper-clipped"})
    text = " ".join(r["notes"])
    assert "No feedback is needed" in text and "W3 input disturbance" in text
    assert "The nominal linear loop is unstable: closed-loop poles 12.45 ± 33.47j" in text
    assert "L0 crosses −180° at 3.53 Hz" in text
    r = evaluate_design({"preset": "paper-model"})
    assert r["open_loop"]["meets_specs"] and "No feedback is needed" in " ".join(r["notes"])
    assert r["unstable_explanation"] is None
