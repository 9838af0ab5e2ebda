"""`qftlab simulate`: JSON output, CSV export, Plotly page, Table 2, and one-line exit-2 errors."""

from __future__ import annotations

import io
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from core_rows import make_rows

from qftlab.cli import main
from qftlab.commands.simulate import PAPER_TABLE2, write_csv
from qftlab.plots import TRACE_NAMES, write_run_html
from qftlab.progress import Progress
from rt_engine.core.channels import CHANNEL_NAMES, N_CHANNELS, csv_header

QFTLAB = Path(sys.executable).with_name("qftlab")
SHORT = ["--duration", "3"]


def run_cli(capsys, *argv):
    try:
        code = main(["simulate", *argv])
    except SystemExit as exc:               # argparse's own checks (choices, types)
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


# ---------------------------------------------------------------- bad input: exit 2, one line
BAD = [
    (["--scale", "-0.4"], "--scale"),
    (["--scale", "nan"], "--scale"),
    (["--scale", "0"], "--scale"),
    (["--scale", "abc"], "--scale"),
    (["--record", "kobe"], "--record"),
    (["--controller", "lqr"], "--controller"),
    (["--dt", "0"], "--dt"),
    (["--dt", "-5e-4"], "--dt"),
    (["--dt", "1e-3"], "--dt"),                    # RK4 unstable (MODEL.md)
    (["--duration", "-1"], "--duration"),
    (["--controller-tf", "{bad json"], "--controller-tf"),
    (["--controller-tf", '{"gain": 0, "zeros": [], "poles": [-1]}'], "--controller-tf"),
    (["--feedback-sign", "2"], "--feedback-sign"),
    (["--csv", "/nonexistent-dir/x.csv"], "--csv"),
    (["--csv", "/tmp/"], "--csv"),
    (["--plot", "/tmp"], "--plot"),
    (["--table", "--csv", "x.csv"], "--table"),
    (["--duration", "1e-4"], "--duration"),                  # shorter than one step
]


@pytest.mark.parametrize("argv,arg", BAD, ids=[" ".join(b[0]) for b in BAD])
def test_bad_input_exits_2_with_one_line(capsys, argv, arg):
    code, out, err = run_cli(capsys, *argv, "--json")
    assert code == 2 and out == ""
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert arg in lines[0] and "Traceback" not in err


@pytest.mark.parametrize("text,problem", [("0,0.1\n0.01,nan\n", "line 2: acceleration"),
                                          ("t,a\n0,0\n0.01,0\n0.03,0.1\n", "line 4: non-uniform")],
                         ids=["nan", "nonuniform"])
def test_bad_user_file_names_line(capsys, tmp_path, text, problem):
    p = tmp_path / "quake.csv"
    p.write_text(text)
    code, out, err = run_cli(capsys, "--record", str(p), "--json")
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and "--record" in err and str(p) in err and problem in err


# ---------------------------------------------------------------- writers on synthetic rows
def test_csv_writer_header_rows_and_values(tmp_path):
    rows = make_rows(1234, 5e-4, x1=lambda t: 0.01 * np.sin(3 * t), f_d=lambda t: 123.456789 * t)
    p = write_csv(tmp_path / "run.csv", rows)
    lines = p.read_text().splitlines()
    assert lines[0] == csv_header() and lines[0].startswith("t [s],ag [m/s^2],x1 [m]")
    assert len(lines) == 1 + 1234
    back = np.loadtxt(p, delimiter=",", skiprows=1)
    assert back.shape == (1234, N_CHANNELS)
    np.testing.assert_allclose(back, rows, rtol=1e-9, atol=1e-300)


def test_plot_page_embeds_plotly_and_names_traces(tmp_path):
    rows = make_rows(50001, 5e-4, x1=lambda t: 0.01 * np.sin(7 * t), xp_des=lambda t: np.sin(7 * t) / 725,
                     xp=lambda t: np.sin(7 * (t - 0.004)) / 725, f_d=lambda t: 500 * np.cos(7 * t))
    p = write_run_html(tmp_path / "run.html", rows, "test run", meta={"controller": "clipped-qft"})
    page = p.read_text()
    assert "plotly.js v" in page or "plotly.js" in page
    assert 'src="https://cdn' not in page                            # plotly.js embedded, no CDN
    for name in TRACE_NAMES:
        assert f'"name":"{name}"' in page, name
    assert "every 3-th sample shown" in page                           # 50001 rows > 20000 per trace
    assert "clipped-qft" in page


class _Tty(io.StringIO):
    def isatty(self):
        return True


def test_progress_bar_only_on_a_terminal():
    tty, pipe = _Tty(), io.StringIO()
    with Progress("run", stream=tty, mininterval=0) as bar:
        bar(0.5)
        bar(3, 4)
    with Progress("run", stream=pipe) as quiet:
        quiet(0.5)
    with Progress("run", enabled=False, stream=tty) as off:
        off(1.0)
    assert "run" in tty.getvalue() and "50%|" in tty.getvalue()
    assert pipe.getvalue() == "" and not quiet.active and not off.active


def test_paper_table2_constant_is_the_papers():
    assert PAPER_TABLE2[("elcentro", "clipped-qft")]["J6"] == 259.64
    assert PAPER_TABLE2[("northridge", "model-qft")]["J3"] == 4.76
    assert len(PAPER_TABLE2) == 6 and all(len(v) == 6 for v in PAPER_TABLE2.values())


# ---------------------------------------------------------------- real simulations
def test_json_run_keys_and_values(capsys, tmp_path):
    csv, html = tmp_path / "r.csv", tmp_path / "r.html"
    code, out, err = run_cli(capsys, "--record", "elcentro", "--scale", "0.4", "--controller", "clipped-qft",
                             *SHORT, "--json", "--csv", str(csv), "--plot", str(html))
    assert code == 0, err
    assert err == ""                                                  # no progress bar with --json
    d = json.loads(out)
    assert out.count("\n") == 1
    for key in ("indices", "record", "scale", "controller", "dt", "steps", "wall_s", "reference"):
        assert key in d
    assert d["record"] == "elcentro" and d["scale"] == 0.4 and d["controller"] == "clipped-qft"
    assert d["dt"] == 5e-4 and d["steps"] == 6000 and d["wall_s"] > 0
    idx = d["indices"]
    for key in ("J1", "J2", "J3", "J4", "J5", "J6", "tracking_delay_ms", "tracking_rms_pct",
                "tracking_peak_pct", "uncontrolled_peak_acc", "uncontrolled_rms_acc"):
        assert isinstance(idx[key], float) and math.isfinite(idx[key]), key
    assert 0 < idx["J1"] < 1.5 and 0 < idx["J3"] < 10 and idx["J5"] > 0 and idx["J6"] > 0
    assert d["controller_tf"]["gain"] == pytest.approx(7802.83)
    lines = csv.read_text().splitlines()
    assert lines[0] == csv_header() and len(lines) == 1 + d["steps"] + 1
    page = html.read_text()
    assert "plotly" in page and "force-velocity loop" in page and "xp_des desired piston displacement" in page


def test_uncontrolled_and_options(capsys):
    code, out, err = run_cli(capsys, "--controller", "uncontrolled", *SHORT, "--json")
    assert code == 0, err
    idx = json.loads(out)["indices"]
    assert idx["J1"] == pytest.approx(1.0) and idx["J5"] == 0 and idx["J6"] == 0
    assert idx["tracking_delay_ms"] is None
    code, out, err = run_cli(capsys, "--controller", "model-qft", "--no-coupling", "--feedback-sign", "-1",
                             "--dt", "2.5e-4", "--duration", "1", "--json")
    assert code == 0, err
    d = json.loads(out)
    assert d["law"]["coupling"] is False and d["dt"] == 2.5e-4 and d["steps"] == 4000


def test_controller_tf_and_user_record(capsys, tmp_path):
    rec = tmp_path / "mine.csv"
    t = np.arange(0, 2.0, 0.01)
    rec.write_text("time [s],acc [g]\n" + "\n".join(f"{a:.2f},{0.3 * math.sin(2 * math.pi * 1.1 * a)}"
                                                    for a in t))
    tf = tmp_path / "g.json"
    tf.write_text(json.dumps({"gain": 5000.0, "zeros": [-10.0], "poles": [-5.0]}))
    code, out, err = run_cli(capsys, "--record", str(rec), "--controller-tf", str(tf), "--json")
    assert code == 0, err
    d = json.loads(out)
    assert d["record"] == "mine" and d["controller_tf"] == {"gain": 5000.0, "zeros": [-10.0], "poles": [-5.0]}
    assert d["steps"] == round(1.99 / 5e-4)


def test_table_json_and_text(capsys):
    code, out, err = run_cli(capsys, "--table", "--duration", "2", "--json")
    assert code == 0, err
    d = json.loads(out)
    assert {(r["record"], r["controller"]) for r in d["rows"]} >= set(PAPER_TABLE2)
    assert len(d["rows"]) == 15
    for r in d["rows"]:
        assert set(r["indices"]) >= {"J1", "J2", "J3", "J4", "J5", "J6"}
        assert (r["paper"] is None) == ((r["record"], r["controller"]) not in PAPER_TABLE2)
    code, out, err = run_cli(capsys, "--table", "--duration", "1")
    assert code == 0, err
    assert "(259.64)" in out and "Loma Prieta" in out and "passive-on" in out


def test_real_subprocess_json_and_error(tmp_path):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    ok = subprocess.run([str(QFTLAB), "simulate", "--controller", "passive-on", "--duration", "1", "--json"],
                        capture_output=True, text=True, timeout=300, env=env)
    assert ok.returncode == 0, ok.stderr
    d = json.loads(ok.stdout)
    assert d["controller"] == "passive-on" and d["steps"] == 2000 and d["indices"]["J5"] > 0
    assert ok.stderr == ""                                           # not a TTY: no progress bar
    bad = subprocess.run([str(QFTLAB), "simulate", "--scale", "nan"], capture_output=True, text=True,
                         timeout=120, env=env)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "--scale" in bad.stderr
    assert "Traceback" not in bad.stderr


def test_channel_names_cover_csv_header():
    assert csv_header().count(",") == len(CHANNEL_NAMES) - 1
