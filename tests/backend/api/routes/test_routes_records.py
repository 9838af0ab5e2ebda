"""Records: the built-ins are listed; AT2/CSV uploads parsed, errors 422 naming the line."""

from __future__ import annotations

from pathlib import Path

import pytest
from bt_utils import queue, sqlite_db

from rt_engine.core.model.ground_motion import BUILTIN_RECORDS, DATA_DIR


@pytest.fixture
def db(tmp_path):
    """SQLite only here: this module tests the API, not the data layer (which runs on both)."""
    yield from sqlite_db(tmp_path)


def _upload(client, h, filename, text, **form):
    return client.post("/api/v1/records", headers=h, files={"file": (filename, text.encode(), "text/plain")},
                       data=form)


def test_builtins_listed_with_pga_and_duration(client, viewer):
    r = client.get("/api/v1/records?source=builtin", headers=viewer).json()
    by = {x["name"]: x for x in r["data"]}
    assert set(by) == set(BUILTIN_RECORDS)
    for name, meta in BUILTIN_RECORDS.items():
        assert abs(by[name]["pga_g"] - meta["pga_g"]) < 6e-4, name
        assert by[name]["npts"] == meta["npts"] and by[name]["dt"] == meta["dt"]
        assert abs(by[name]["duration"] - (meta["npts"] - 1) * meta["dt"]) < 1e-9


def test_upload_csv_then_run_it(client, operator):
    text = "time [s],accel [g]\n" + "".join(f"{k * 0.01:.2f},{0.1 * (k % 7 - 3):.3f}\n" for k in range(300))
    r = _upload(client, operator, "mine.csv", text)
    assert r.status_code == 201, r.text
    rec = r.json()
    assert rec["name"] == "mine" and rec["source"] == "upload" and rec["npts"] == 300 and rec["dt"] == 0.01
    assert abs(rec["pga_g"] - 0.3) < 1e-12
    ids = queue(client, operator, record={"upload_id": rec["id"]})
    assert client.get(f"/api/v1/runs/{ids[0]}", headers=operator).json()["record"] == "mine"
    ids = queue(client, operator, record="mine")
    assert len(ids) == 1
    data = client.get(f"/api/v1/records/{rec['id']}/data", headers=operator).json()
    assert len(data["accel_g"]) == 300 and data["accel_g"][0] == -0.3


def test_upload_at2(client, operator):
    text = (Path(DATA_DIR) / BUILTIN_RECORDS["elcentro"]["file"]).read_text()
    r = _upload(client, operator, "ELC.AT2", text, name="elc-copy")
    assert r.status_code == 201, r.text
    assert r.json()["name"] == "elc-copy" and r.json()["npts"] == 4000


def test_bad_csv_is_422_naming_the_line(client, operator):
    r = _upload(client, operator, "bad.csv", "0,0.1\n0.01,0.2\n0.02,abc\n")
    assert r.status_code == 422
    assert r.json()["errors"][0]["loc"] == ["body", "file"] and "line 3" in r.json()["detail"]


def test_bad_at2_header_is_422(client, operator):
    r = _upload(client, operator, "x.at2", "a\nb\nc\nno header here\n1 2 3\n")
    assert r.status_code == 422 and "line" in r.json()["detail"]


def test_name_clashes_are_409(client, operator):
    text = "0,0.1\n0.01,0.2\n0.02,0.1\n"
    assert _upload(client, operator, "elcentro.csv", text).status_code == 409
    assert _upload(client, operator, "a.csv", text, name="dup").status_code == 201
    assert _upload(client, operator, "b.csv", text, name="dup").status_code == 409


def test_binary_upload_is_422(client, operator):
    r = client.post("/api/v1/records", headers=operator, files={"file": ("x.csv", b"\x00\x01\x02", "x/y")})
    assert r.status_code == 422


def test_viewer_cannot_upload(client, viewer):
    assert _upload(client, viewer, "a.csv", "0,1\n1,2\n").status_code == 403
