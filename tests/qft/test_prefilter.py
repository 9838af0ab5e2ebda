"""Automatic prefilter design on a textbook tracking problem, checked independently."""

import numpy as np
import pytest

from qftlab.cli import main
from rt_engine.core.qft import Zpk, evaluate_design

# plant k/(s(s+a)), k in [1, 10], a in [1, 5]; W6b = 1.1·4/(s²+2.4s+4) (underdamped 2nd order),
# W6a = 0.9·180/((s+1)(s+3)(s+6)(s+10)) (overdamped 4th order); G found by the auto shaper (rounded)
TRACK = {
    "name": "tracking-textbook", "plant": {"num": ["k"], "den": [1, "a", 0]},
    "params": {"k": {"interval": [1, 10], "n": 4}, "a": {"interval": [1, 5], "n": 4}},
    "frequencies_hz": [0.05, 0.2, 0.5, 1.0],
    "grid": {"f_min_hz": 0.005, "f_max_hz": 20, "n": 200},
    "specs": [{"type": "stability", "weight": 1.5},
              {"type": "tracking", "lower": {"num": [0.9 * 180], "den": [1, 20, 127, 288, 180]},
               "upper": {"num": [1.1 * 4], "den": [1, 2.4, 4]}}],
    "controller": {"gain": 31447.0, "zeros": [-2.142], "poles": [-479.2, -21.56]},
}


def test_auto_prefilter_passes_the_independent_recheck():
    base = evaluate_design(TRACK)
    assert base["validation"][1]["ok"] and base["validation"][1]["with_prefilter"] is False   # spread met
    r = evaluate_design({**TRACK, "auto_prefilter": True})
    a = r["auto_prefilter"]
    assert a["recheck"]["ok"] and a["band_feasible"], a["message"]
    assert r["verdict"]["ok"] and r["validation"][1]["with_prefilter"] is True
    # independent check, here from scratch: W6a <= |F T| <= W6b for every plant on a fresh grid
    F = Zpk.from_json(r["prefilter"])
    assert np.all(F.poles.real < 0)
    w = 2 * np.pi * np.logspace(np.log10(0.005), np.log10(20), 997)
    s = 1j * w
    G = Zpk.from_json(TRACK["controller"]).response(w)
    lo = np.abs(0.9 * 180 / np.polyval([1, 20, 127, 288, 180], s))
    hi = np.abs(1.1 * 4 / np.polyval([1, 2.4, 4], s))
    for k in np.linspace(1, 10, 4):
        for aa in np.linspace(1, 5, 4):
            L = G * k / (s * (s + aa))
            ft = np.abs(F.response(w) * L / (1 + L))
            assert np.all(ft <= hi * (1 + 1e-3)) and np.all(ft >= lo * (1 - 1e-3))
    # without a prefilter (F = 1) the band is missed: the design did real work
    L = G * 10 / (s * (s + 1))
    assert np.any(np.abs(L / (1 + L)) > hi)


def test_auto_prefilter_errors_and_cli(capsys):
    with pytest.raises(ValueError, match="^auto_prefilter: the design has no tracking spec"):
        evaluate_design({"preset": "paper-model", "auto_prefilter": True})
    with pytest.raises(ValueError, match=r"^auto_prefilter.n_poles"):
        evaluate_design({**TRACK, "auto_prefilter": {"n_poles": 99}})
    assert main(["design", "--preset", "paper-model", "--auto-prefilter"]) == 2
    assert "auto_prefilter: the design has no tracking spec" in capsys.readouterr().err
