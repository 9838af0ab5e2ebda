"""Export of a design's controller (python-control snippet, MATLAB text, JSON) and the CLI's
--export and --simulate."""

import json
import re
import subprocess
import sys

import control
import numpy as np
import pytest

from qftlab.cli import main
from rt_engine.core.qft import Zpk, evaluate_design
from rt_engine.core.qft.export import export_controller
from rt_engine.core.qft.presets import preset

W = np.logspace(-1, 3, 40)


@pytest.mark.parametrize("name", ["paper-clipped", "paper-model"])
def test_python_snippet_rebuilds_the_controller(name):
    c = preset(name)["controller"]
    G = Zpk.from_json(c)
    ns = {}
    exec(export_controller(c, "python"), ns)                # noqa: S102 - the exported snippet
    for var in ("G", "G_zpk"):
        assert isinstance(ns[var], control.TransferFunction)
        np.testing.assert_allclose(np.asarray(ns[var](1j * W)).ravel(), G.response(W), rtol=1e-9)


def test_matlab_text_has_zpk_and_tf_with_every_root():
    c = preset("paper-model")["controller"]
    text = export_controller(c, "matlab")
    zpk_line = next(line for line in text.splitlines() if line.startswith("G = zpk("))
    roots = re.findall(r"(-?[0-9.e-]+)([+-][0-9.e-]+)i", zpk_line)
    assert len(roots) == 8                                   # 4 complex zeros + 4 complex poles
    got = np.sort_complex(np.array([complex(float(a), float(b)) for a, b in roots[:4]]))
    want = np.sort_complex(np.array([complex(*z) for z in c["zeros"]]))
    np.testing.assert_allclose(got, want, rtol=1e-12)
    assert zpk_line.rstrip().endswith(", 67.35);")
    tf_line = next(line for line in text.splitlines() if line.startswith("G_tf = tf("))
    num = [float(x) for x in tf_line.split("[")[1].split("]")[0].split()]
    np.testing.assert_allclose(num, Zpk.from_json(c).num_den()[0], rtol=1e-12)


def test_json_roundtrip_and_zero_controller():
    c = preset("paper-clipped")["controller"]
    d = json.loads(export_controller(c, "json"))
    np.testing.assert_allclose(Zpk.from_json({k: d[k] for k in ("gain", "zeros", "poles")}).response(W),
                               Zpk.from_json(c).response(W), rtol=1e-12)
    z = {"gain": 0.0, "zeros": [], "poles": []}
    assert json.loads(export_controller(z, "json"))["num"] == [0.0]
    assert "tf(0)" in export_controller(z, "matlab")
    ns = {}
    exec(export_controller(z, "python"), ns)                # noqa: S102
    assert np.all(np.asarray(ns["G"](1j * W)) == 0)
    assert "'InputDelay', 0.01" in export_controller({"gain": 2, "delay": 0.01}, "matlab")
    with pytest.raises(ValueError, match="^format"):
        export_controller(c, "simulink")


def test_cli_export_and_simulate(capsys):
    assert main(["design", "--preset", "paper-model", "--export", "python"]) == 0
    ns = {}
    exec(capsys.readouterr().out, ns)                       # noqa: S102
    np.testing.assert_allclose(np.asarray(ns["G"](1j * W)).ravel(),
                               Zpk.from_json(preset("paper-model")["controller"]).response(W), rtol=1e-9)
    assert main(["design", "--preset", "paper-model", "--simulate", "--json"]) == 0
    td = json.loads(capsys.readouterr().out)["time_domain"]
    assert td["law"] == "model-qft" and len(td["rows"]) == 9
    labels = {(r["record"], r["controller"]) for r in td["rows"]}
    assert ("northridge", "passive-on") in labels and ("elcentro", "paper Eq 50") in labels
    # the design here is Eq 50 itself: its row equals the paper row
    by = {(r["record"], r["controller"]): r["indices"] for r in td["rows"]}
    assert by[("elcentro", "design")] == by[("elcentro", "paper Eq 50")]


def test_cli_simulate_of_g_zero_is_one_line_exit_2():
    # the paper-clipped specs are met by G = 0: auto returns it, and there is nothing to simulate
    p = subprocess.run([sys.executable, "-m", "qftlab", "design", "--preset", "paper-clipped", "--auto",
                        "--simulate"], capture_output=True, text=True, timeout=300)
    assert p.returncode == 2 and "G = 0" in p.stderr and len(p.stderr.strip().splitlines()) == 1


def test_auto_on_paper_presets_returns_g_zero_and_says_so():
    r = evaluate_design({"preset": "paper-clipped", "auto": True})
    assert r["auto"]["trivial"] and r["controller"]["gain"] == 0
    assert r["verdict"]["ok"] and "No feedback is needed" in " ".join(r["notes"])
