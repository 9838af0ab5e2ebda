"""Ground-motion loaders: the shared README's NPTS/DT/PGA/t(PGA) table, scaling, resampling and
every bad-file case (RecordError names the file, the line and the problem)."""

from __future__ import annotations

import hashlib
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rt_engine.core.model.ground_motion import (
    BUILTIN_RECORDS,
    DATA_DIR,
    G,
    GroundMotion,
    RecordError,
    load_record,
    parse_at2,
    parse_csv,
)

# rt_engine/core/data/ground_motions/README.md (computed from the files): NPTS, DT, PGA g, t(PGA) s
README_TABLE = {
    "IELC180_legacy.AT2": (4000, 0.01, 0.3129, 2.15),
    "RSN6_IMPVALL_ELC180.AT2": (5372, 0.01, 0.2808, 2.18),
    "RSN753_LOMAP_CLS000.AT2": (7997, 0.005, 0.6447, 2.62),
    "LOMAP_G03000_legacy.AT2": (7989, 0.005, 0.5550, 5.12),
    "RSN1086_NORTHR_SYL360.AT2": (2000, 0.02, 0.8434, 4.20),
}
NAMES = {"elcentro": "IELC180_legacy.AT2", "elcentro-ngawest2": "RSN6_IMPVALL_ELC180.AT2",
         "lomaprieta": "RSN753_LOMAP_CLS000.AT2", "lomaprieta-gilroy3": "LOMAP_G03000_legacy.AT2",
         "northridge": "RSN1086_NORTHR_SYL360.AT2"}

LEGACY = "PEER STRONG MOTION DATABASE RECORD.\nEVENT\nACCELERATION TIME HISTORY IN UNITS OF G.\n"
NGA = "PEER NGA STRONG MOTION DATABASE RECORD\nEVENT\nACCELERATION TIME SERIES IN UNITS OF G\n"


@pytest.mark.parametrize("name", list(NAMES), ids=list(NAMES))
def test_builtin_records_reproduce_readme_table(name):
    npts, dt, pga, t_pga = README_TABLE[NAMES[name]]
    r = load_record(name)
    assert BUILTIN_RECORDS[name]["file"] == NAMES[name]
    assert r.npts == npts == BUILTIN_RECORDS[name]["npts"]
    assert r.dt == pytest.approx(dt, rel=1e-12)
    assert r.pga_g == pytest.approx(pga, abs=5e-5)
    assert abs(r.t_pga - t_pga) <= r.dt + 1e-9
    assert BUILTIN_RECORDS[name]["pga_g"] == pytest.approx(r.pga_g, abs=5e-5)
    assert r.scale == 0.4 and r.name == name and NAMES[name] in r.source


def test_builtin_files_match_readme_sha256():
    readme = (DATA_DIR / "README.md").read_text()
    for fname in README_TABLE:
        digest = hashlib.sha256((DATA_DIR / fname).read_bytes()).hexdigest()
        assert f"{digest}  {fname}" in readme


def test_default_is_legacy_elcentro_and_scaling_in_si():
    r = load_record("elcentro", scale=0.4)
    assert r.accel_g[0] == pytest.approx(-0.6403182e-02)
    np.testing.assert_allclose(r.accel, r.accel_g * 0.4 * G)
    assert float(np.max(np.abs(r.accel))) == pytest.approx(0.3129 * 0.4 * 9.80665, abs=1e-3)
    assert r.duration == pytest.approx(39.99)
    assert r.with_scale(1.0).scaled_pga_g == pytest.approx(r.pga_g)


def test_resample_linear_and_end_handling():
    r = GroundMotion("ramp", 0.01, [0.0, 1.0, 2.0, 3.0], scale=1.0)
    a = r.resample(0.0025)
    assert a.size == 13                              # t = 0 .. 0.03, last sample kept, no extrapolation
    np.testing.assert_allclose(a / G, np.arange(13) * 0.25, atol=1e-12)
    padded = r.resample(0.005, duration=0.05)         # beyond the record: the ground is at rest
    np.testing.assert_allclose(padded / G, [0, 0.5, 1, 1.5, 2, 2.5, 3, 0, 0, 0, 0], atol=1e-12)
    el = load_record("elcentro").resample(5e-4)
    assert el.size == 79981
    assert el[::20] == pytest.approx(load_record("elcentro").accel, abs=1e-12)


@pytest.mark.parametrize("bad", [-0.4, 0.0, float("nan"), float("inf"), "x"], ids=str)
def test_bad_scale(bad):
    with pytest.raises(RecordError, match="scale"):
        load_record("elcentro", scale=bad)


def test_both_at2_header_styles_and_oldest():
    legacy = parse_at2(LEGACY + "NPTS=     6, DT= .01000 SEC\n .1E+00 -.2E+00 .3\n .4 .5 -.6\n", "l")
    nga = parse_at2(NGA + "NPTS=      6, DT=   .0050 SEC,      \n .1 -.2 .3 .4 .5\n -.6\n", "n")
    oldest = parse_at2("A\nB\nC\n    6    .0200    NPTS, DT\n .1 -.2 .3 .4 .5 -.6\n", "o")
    for r, dt in ((legacy, 0.01), (nga, 0.005), (oldest, 0.02)):
        assert r.npts == 6 and r.dt == dt
        np.testing.assert_allclose(r.accel_g, [0.1, -0.2, 0.3, 0.4, 0.5, -0.6])
        assert r.pga_g == pytest.approx(0.6) and r.t_pga == pytest.approx(5 * dt)


def test_user_files_by_extension_and_sniffing(write):
    at2 = write("mine.AT2", LEGACY + "NPTS= 3, DT= .01 SEC\n .1 .2 .3\n")
    sniff = write("mine.dat", NGA + "NPTS= 3, DT= .01 SEC,\n .1 .2 .3\n")
    csv = write("mine.csv", "time [s],acc [g]\n0,0.1\n0.01,0.2\n0.02,-0.3\n")
    for p in (at2, sniff, csv):
        r = load_record(p, scale=2.0)
        assert r.npts == 3 and r.dt == pytest.approx(0.01) and r.scale == 2.0
        assert r.name == "mine" and str(p) == r.source
    assert load_record(str(csv)).pga_g == pytest.approx(0.3)


def test_csv_variants():
    r = parse_csv("# comment\n\n0.0 0.1\n0.02 0.2\n0.04 0.3\n", "ws")
    assert r.dt == pytest.approx(0.02) and r.units == "g"
    si = parse_csv("t [s];a [m/s^2]\n0;9.80665\n0.01;-19.6133\n", "si")
    np.testing.assert_allclose(si.accel_g, [1.0, -2.0])
    assert si.units == "m/s^2"
    printed = parse_csv("\n".join(f"{k * 0.001:.3f},{math.sin(k)}" for k in range(1000)), "rounded")
    assert printed.dt == pytest.approx(0.001) and printed.npts == 1000


BAD_AT2 = [
    ("empty", "", 1, "empty file"),
    ("blank", "\n  \n", 1, "empty file"),
    ("no-npts", LEGACY + "DT= .01 SEC\n .1 .2\n", None, "missing NPTS"),
    ("no-dt", LEGACY + "NPTS=  2, X\n .1 .2\n", 4, "missing DT"),
    ("few", LEGACY + "NPTS=  4, DT= .01 SEC\n .1 .2\n .3\n", 6, "NPTS mismatch.*NPTS=4.*3 values"),
    ("many", LEGACY + "NPTS=  2, DT= .01 SEC\n .1 .2\n .3\n", 6, "more values than NPTS=2"),
    ("token", LEGACY + "NPTS=  3, DT= .01 SEC\n .1 .2\n abc\n", 6, "non-numeric value 'abc'"),
    ("nan", LEGACY + "NPTS=  3, DT= .01 SEC\n .1 NaN .3\n", 5, "not finite"),
    ("inf", NGA + "NPTS=  3, DT= .01 SEC,\n .1 .2\n inf\n", 6, "not finite"),
    ("dt0", LEGACY + "NPTS=  3, DT= 0.0 SEC\n .1 .2 .3\n", 4, "DT must be > 0"),
    ("dtbad", LEGACY + "NPTS=  3, DT= x SEC\n .1 .2 .3\n", 4, "missing DT|non-numeric DT"),
]


@pytest.mark.parametrize("case", BAD_AT2, ids=[c[0] for c in BAD_AT2])
def test_bad_at2_names_file_line_problem(case, write):
    _, text, line, problem = case
    p = write("bad.AT2", text)
    with pytest.raises(RecordError, match=problem) as info:
        load_record(p)
    assert str(p) in str(info.value)
    if line is not None:
        assert info.value.line == line and f"line {line}:" in str(info.value)


BAD_CSV = [
    ("empty", "", 1, "empty file"),
    ("cols", "t,a\n0,0.1\n0.01,0.2,5\n", 3, "expected 2 columns.*found 3"),
    ("token", "t,a\n0,0.1\n0.01,zz\n", 3, "non-numeric acceleration 'zz'"),
    ("nan", "0,0.1\n0.01,nan\n", 2, "not finite"),
    ("one-row", "t,a\n0,0.1\n", 2, "at least 2 data rows"),
    ("nonuniform", "0,0.1\n0.01,0.2\n0.02,0.1\n0.035,0.0\n", 4, "non-uniform time step"),
    ("decreasing", "0.02,0.1\n0.01,0.2\n", 2, "time must increase"),
]


@pytest.mark.parametrize("case", BAD_CSV, ids=[c[0] for c in BAD_CSV])
def test_bad_csv_names_file_line_problem(case, write):
    _, text, line, problem = case
    p = write("bad.csv", text)
    with pytest.raises(RecordError, match=problem) as info:
        load_record(p)
    assert info.value.line == line and str(p) in str(info.value)


def test_missing_binary_and_unknown(write, tmp_path):
    with pytest.raises(RecordError, match="unknown record.*elcentro.*no such file"):
        load_record("kobe")
    b = tmp_path / "x.AT2"
    b.write_bytes(b"\x00\x01\x02NPTS")
    with pytest.raises(RecordError, match="not a text file"):
        load_record(b)
    with pytest.raises(RecordError, match="not a regular file"):
        load_record(tmp_path)
    assert issubclass(RecordError, ValueError)


def test_groundmotion_validation_and_dict_roundtrip():
    with pytest.raises(RecordError, match="dt must be"):
        GroundMotion("x", 0.0, [0.0, 1.0])
    with pytest.raises(RecordError, match="not finite"):
        GroundMotion("x", 0.01, [0.0, float("nan")])
    r = load_record("northridge", scale=0.5)
    back = GroundMotion.from_dict(r.to_dict())
    assert back.name == r.name and back.dt == r.dt and back.scale == 0.5
    np.testing.assert_array_equal(back.accel_g, r.accel_g)
    with pytest.raises(RecordError, match="missing field 'dt'"):
        GroundMotion.from_dict({"name": "x", "accel_g": [0, 1]})


@settings(max_examples=40, deadline=None)
@given(values=st.lists(st.floats(-3, 3, allow_nan=False), min_size=2, max_size=60),
       per_line=st.integers(1, 8), dt=st.sampled_from([0.005, 0.01, 0.02]), nga=st.booleans())
def test_at2_and_csv_roundtrip(values, per_line, dt, nga):
    header = (NGA + f"NPTS= {len(values):6d}, DT= {dt:.4f} SEC,\n") if nga else \
        (LEGACY + f"NPTS= {len(values):5d}, DT= {dt:.5f} SEC\n")
    body = "\n".join(" ".join(f"{v:.7E}" for v in values[i:i + per_line])
                     for i in range(0, len(values), per_line))
    r = parse_at2(header + body + "\n", "h")
    np.testing.assert_allclose(r.accel_g, values, rtol=1e-6, atol=1e-12)
    assert r.dt == dt and r.npts == len(values)
    c = parse_csv("\n".join(f"{k * dt:.4f},{v!r}" for k, v in enumerate(values)), "c")
    np.testing.assert_array_equal(c.accel_g, values)
    assert c.dt == pytest.approx(dt, rel=1e-9)
