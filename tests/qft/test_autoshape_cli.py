"""Automatic loop shaping, bad input, the CLI and the plotting layer."""

import json
import subprocess
import sys
import time

import numpy as np
import pytest

from qftlab.cli import main
from qftlab.nichols import mn_grid, nichols_figure
from rt_engine.core.qft import Zpk, evaluate_design
from rt_engine.core.qft.autoshape import autoshape, recheck_controller
from rt_engine.core.qft.design import evaluator_for, parse_description

FEEDBACK_NEEDED = {
    "name": "needs-feedback", "plant": {"num": ["k"], "den": [1, "a", 0]},
    "params": {"k": {"interval": [1, 10], "n": 4}, "a": {"interval": [1, 5], "n": 4}},
    "frequencies_hz": [0.02, 0.1, 0.5, 2],
    "specs": [{"type": "stability", "weight": 1.3},
              {"type": "sensitivity", "weight": {"table": [[0.01, 0.05], [0.1, 0.5], [1, 1.3]]}}],
    "controller": {"gain": 1, "zeros": [-1], "poles": [-10]},
}


def test_autoshape_finds_a_controller_that_passes_the_recheck():
    d = parse_description(FEEDBACK_NEEDED)
    ev = evaluator_for(d)
    assert recheck_controller(ev, d.controller)["ok"] is False     # the seed does not meet the specs
    rep = autoshape(ev, {"time_limit_s": 4, "seed": 1}, seed_controller=d.controller, clock=time.monotonic)
    assert rep["recheck"]["ok"] and not rep["trivial"]
    assert rep["elapsed_s"] < 8
    G = rep["controller_zpk"]
    res = evaluate_design({**FEEDBACK_NEEDED, "controller": G.to_json()})
    assert res["verdict"]["ok"], res["verdict"]["summary"]
    assert all(p["margin_db"] is None or p["margin_db"] >= -1e-6 for p in res["design_points"])


@pytest.mark.parametrize("preset", ["paper-clipped", "paper-model"])
def test_autoshape_presets_hf_gain_no_higher_than_paper(preset):
    r = evaluate_design({"preset": preset, "auto": True}, clock=time.monotonic)
    a = r["auto"]
    assert a["recheck"]["ok"] and a["elapsed_s"] < 5
    assert a["hf_gain"] <= a["seed_hf_gain"]
    assert r["verdict"]["ok"]


@pytest.mark.parametrize("desc, field", [
    ({"preset": "paper-clipped", "bogus": 1}, "bogus"),
    ({"preset": "nope"}, "preset"),
    ({"preset": "paper-clipped", "specs": []}, "specs"),
    ({"preset": "paper-clipped", "specs": [{"type": "speed", "weight": 1}]}, r"specs\[0\].type"),
    ({"preset": "paper-clipped", "specs": [{"type": "stability", "weight": 0}]}, r"specs\[0\].weight"),
    ({"preset": "paper-clipped", "controller": {"gain": 1, "zeros": [-1, -2], "poles": [-3]}}, "controller"),
    ({"preset": "paper-clipped", "controller": {"gain": 1, "zeros": [[-1, 2]], "poles": [-3, -4]}},
     "controller.zeros"),
    ({"preset": "paper-clipped", "params": {"m1": 1, "c11": {"interval": [2, 1]}, "k11": 1}}, "params.c11"),
    ({"preset": "paper-clipped", "plant": {"num": ["1"], "den": ["m1", "c11 +", "k11"]}}, r"plant.den\[1\]"),
    ({"preset": "paper-clipped", "plant": {"num": ["q"], "den": ["m1", "c11", "k11"]}}, r"plant.num\[0\]"),
    ({"preset": "paper-clipped", "plant": {"num": ["__import__('os')"], "den": [1]}}, r"plant.num\[0\]"),
    ({"preset": "paper-clipped", "frequencies_hz": [1, -2]}, "frequencies_hz"),
    ({"frd": {"frequencies_hz": [1.0], "points": [[]], "nominal": [[1, 0]]},
      "specs": [{"type": "stability", "weight": 2}]}, "frd.points"),
    ({"preset": "paper-clipped", "phase_step_deg": 0}, "phase_step_deg"),
    ({"preset": "paper-clipped", "auto": {"n_real_zeros": 5, "n_real_poles": 1}}, "auto"),
])
def test_bad_input_names_the_field(desc, field):
    with pytest.raises(ValueError, match=rf"^{field}"):
        evaluate_design(desc)


def test_frd_template_gives_bounds_and_margins():
    w = 2 * np.pi * np.array([0.5, 1.0])
    pts = [[[float((1 / (1j * x * k + 1)).real), float((1 / (1j * x * k + 1)).imag)] for k in (0.5, 1, 2)]
           for x in w]
    nom = [p[1] for p in pts]
    r = evaluate_design({"frd": {"frequencies_hz": [0.5, 1.0], "points": pts, "nominal": nom},
                         "specs": [{"type": "stability", "weight": 2}], "controller": {"gain": 1.0}})
    assert r["n_template_points"] == 3 and r["stability"]["checked"] is False
    assert all(p["in_bounds"] for p in r["design_points"])


def test_cli_json_and_summary(capsys):
    assert main(["design", "--preset", "paper-model", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["verdict"]["ok"] is True
    assert main(["design", "--preset", "paper-clipped"]) == 0
    text = capsys.readouterr().out
    assert "UNSTABLE" in text and "NOT OK" in text


def test_cli_file_yaml_auto_and_plot(tmp_path, capsys):
    import yaml

    f = tmp_path / "d.yaml"
    f.write_text(yaml.safe_dump({"preset": "paper-model", "name": "from-yaml"}))
    html = tmp_path / "out.html"
    assert main(["design", "--file", str(f), "--auto", "--json", "--plot", str(html)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["name"] == "from-yaml" and out["auto"]["recheck"]["ok"]
    assert html.stat().st_size > 100_000 and "Nichols chart" in html.read_text()


def test_cli_bad_input_is_one_line_exit_2(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"preset": "paper-clipped", "specs": [{"type": "bogus", "weight": 1}]}))
    for args in (["--file", str(bad)], ["--preset", "nope"], ["--file", str(tmp_path / "missing.json")], []):
        p = subprocess.run([sys.executable, "-m", "qftlab", "design", *args], capture_output=True, text=True,
                           timeout=120)
        assert p.returncode == 2, (args, p.stderr)
        assert len(p.stderr.strip().splitlines()) == 1 and "Traceback" not in p.stderr


def test_nichols_figure_has_grid_bounds_and_loop():
    r = evaluate_design({"preset": "paper-model"})
    fig = nichols_figure(r)
    names = [t["name"] for t in fig["data"]]
    assert "L0" in names and sum(n.startswith("bound") for n in names) == 3
    # the 0 dB M-circle of |T| = 1 is the vertical line |L| = ... : Re L = -1/2
    m0 = next(c for c in mn_grid() if c["kind"] == "M" and c["value"] == 0)
    L = 10 ** (np.array(m0["mag_db"]) / 20) * np.exp(1j * np.radians(m0["phase_deg"]))
    np.testing.assert_allclose(L.real, -0.5, atol=1e-9)


def test_zpk_checked_constructor():
    with pytest.raises(ValueError, match="improper"):
        Zpk(1.0, [-1, -2], [-3])
