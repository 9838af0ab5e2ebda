"""Exports (.mat, .h5, .zip, .csv) of a run, a comparison and a study, read back with scipy.io,
h5py, zipfile and csv and compared with the stored samples; on SQLite and Postgres."""

from __future__ import annotations

import csv
import io
import json
import zipfile

import h5py
import numpy as np
import pytest
from bt_utils import queue, run_to_running
from scipy.io import loadmat
from support.results import finished_run

from rt_engine.core.channels import CHANNELS, N_CHANNELS

API = "/api/v1"
def _filename(r) -> str:
    return r.headers["content-disposition"].split('filename="')[1].rstrip('"')


def test_mat_round_trip_every_channel_units_and_metadata(client, admin, finished, sim):
    run_id = finished
    r = client.get(f"{API}/runs/{run_id}/export?format=mat", headers=admin)
    assert r.status_code == 200, r.text
    assert _filename(r) == f"run-{run_id}-elcentro-model-qft.mat"
    m = loadmat(io.BytesIO(r.content), simplify_cells=True)
    for i, c in enumerate(CHANNELS):
        np.testing.assert_array_equal(m["signals"][c.name], sim.signals[:, i])
        assert m["units"][c.name] == c.unit
    np.testing.assert_array_equal(m["signals"]["row"], np.arange(len(sim.signals)))
    meta = m["meta"]
    assert meta["run_id"] == run_id and meta["record"] == "elcentro" and meta["controller"] == "model-qft"
    assert meta["Ts"] == pytest.approx(5e-4) and meta["scale"] == pytest.approx(0.4)
    assert meta["indices"]["J1"] == pytest.approx(sim.indices["J1"])
    assert meta["paper_table2"]["J6"] == pytest.approx(346.05)
    assert meta["provenance"]["git_commit"] == "abc123"
    assert meta["telemetry"]["mean_step_us"] == pytest.approx(12.5)
    assert "law" in meta["spec"] and meta["spec"]["controller"] == "model-qft"
    assert json.loads(m["meta_json"])["snapshot"]["provenance"]["spec_sha256"] == "f" * 64


def test_h5_round_trip_datasets_with_unit_attributes(client, admin, finished, sim):
    run_id = finished
    r = client.get(f"{API}/runs/{run_id}/export?format=h5", headers=admin)
    assert r.status_code == 200, r.text
    assert _filename(r) == f"run-{run_id}-elcentro-model-qft.h5"
    with h5py.File(io.BytesIO(r.content), "r") as h:
        for i, c in enumerate(CHANNELS):
            np.testing.assert_array_equal(h["signals"][c.name][()], sim.signals[:, i])
            assert h["signals"][c.name].attrs["unit"] == c.unit
        assert h["meta"].attrs["run_id"] == run_id
        assert h["meta"].attrs["Ts"] == pytest.approx(5e-4)
        assert h["meta/indices"].attrs["J3"] == pytest.approx(sim.indices["J3"])
        assert h["meta/provenance"].attrs["git_commit"] == "abc123"
        assert h["meta/units"].attrs["f_d"] == "N"
        meta = json.loads(h.attrs["meta_json"])
    assert meta["law"] == meta["spec"]["law"] and meta["controller"] == "model-qft"


def test_zip_holds_csv_and_json_sidecar(client, admin, finished, sim):
    run_id = finished
    r = client.get(f"{API}/runs/{run_id}/export?format=zip", headers=admin)
    assert r.status_code == 200, r.text
    stem = f"run-{run_id}-elcentro-model-qft"
    assert _filename(r) == stem + ".zip"
    z = zipfile.ZipFile(io.BytesIO(r.content))
    assert sorted(z.namelist()) == [stem + ".csv", stem + ".json"]
    meta = json.loads(z.read(stem + ".json"))
    assert meta["run_id"] == run_id and meta["scale"] == 0.4 and meta["Ts"] == 5e-4
    assert meta["units"]["a1"] == "m/s^2" and {c["name"]: c["unit"] for c in meta["columns"]}["F"] == "N"
    assert meta["law"] and meta["provenance"]["git_commit"] == "abc123"
    rows = list(csv.reader(io.StringIO(z.read(stem + ".csv").decode())))
    assert rows[0][:3] == ["t [s]", "ag [m/s^2]", "x1 [m]"]
    got = np.array(rows[1:], dtype=float)
    np.testing.assert_allclose(got[:, :N_CHANNELS], sim.signals, rtol=1e-13, atol=0)


def test_signals_csv_is_named_after_the_run(client, admin, finished):
    run_id = finished
    r = client.get(f"{API}/runs/{run_id}/signals.csv", headers=admin)
    assert r.status_code == 200
    assert _filename(r) == f"run-{run_id}-elcentro-model-qft.csv"


def test_export_of_a_run_with_a_gap_keeps_row_indices(client, admin, engine_headers, engine_id, sim):
    queue(client, admin)
    rid = run_to_running(client, engine_headers, engine_id, n_steps=300)
    for s in (0, 200):                       # rows 100..199 never arrive
        client.post(f"{API}/engine/runs/{rid}/samples?start={s}",
                    headers={**engine_headers, "Content-Type": "application/octet-stream"},
                    content=np.ascontiguousarray(sim.signals[s:s + 100], "<f8").tobytes())
    m = loadmat(io.BytesIO(client.get(f"{API}/runs/{rid}/export?format=mat", headers=admin).content),
                simplify_cells=True)
    np.testing.assert_array_equal(m["signals"]["row"], np.r_[0:100, 200:300])
    np.testing.assert_array_equal(m["signals"]["x1"], sim.signals[np.r_[0:100, 200:300], 2])
    assert m["meta"]["state"] == "running" and m["meta"]["partial"]


def test_comparison_export_indices_beside_the_paper(client, admin, engine_headers, engine_id, sim):
    a = finished_run(client, admin, engine_headers, engine_id, sim.signals[:400], sim.indices)
    b = finished_run(client, admin, engine_headers, engine_id, sim.signals[:400], {"J1": 0.5},
                     controller="passive-on")
    for fmt in ("mat", "h5", "zip", "csv"):
        r = client.get(f"{API}/runs/export?ids={a},{b}&format={fmt}", headers=admin)
        assert r.status_code == 200, (fmt, r.text)
        assert _filename(r) == f"compare-runs-{a}-{b}.{fmt}"
    m = loadmat(io.BytesIO(client.get(f"{API}/runs/export?ids={a},{b}&format=mat", headers=admin).content),
                simplify_cells=True)
    np.testing.assert_array_equal(m["indices"]["run_id"], [a, b])
    assert list(m["indices"]["controller"]) == ["model-qft", "passive-on"]
    assert m["indices"]["J1"][0] == pytest.approx(sim.indices["J1"]) and m["indices"]["J1"][1] == 0.5
    assert m["indices"]["paper_J6"][0] == pytest.approx(346.05) and np.isnan(m["indices"]["paper_J6"][1])
    assert np.isnan(m["indices"]["J2"][1])
    assert m["units"]["J3"] == "cm"
    r = client.get(f"{API}/runs/export?ids={b},{a}&format=h5", headers=admin)
    with h5py.File(io.BytesIO(r.content)) as h:
        np.testing.assert_array_equal(h["indices/run_id"][()], [b, a])
        assert h["indices/J4"].attrs["unit"] == "m/s^2"
        assert [s.decode() for s in h["indices/record"][()]] == ["elcentro", "elcentro"]
    rows = list(csv.reader(io.StringIO(client.get(f"{API}/runs/export?ids={a}&format=csv",
                                                  headers=admin).text)))
    assert rows[0][:3] == ["run_id [1]", "record", "earthquake"] and float(rows[1][0]) == a


@pytest.mark.parametrize("url, field", [
    ("/runs/1/export?format=xls", "format"),
    ("/runs/1/export", "format"),
    ("/runs/export?ids=1,x&format=mat", "ids"),
    ("/runs/export?ids=&format=mat", "ids"),
    ("/runs/0/export?format=mat", "run_id"),
    ("/studies/1/export?format=pdf", "format"),
    ("/runs/1/report.docx", "kind"),
    ("/runs/report.html?ids=a", "ids"),
])
def test_bad_input_is_422_naming_the_field(client, admin, url, field):
    r = client.get(API + url, headers=admin)
    assert r.status_code == 422, r.text
    assert field in [e["loc"][-1] for e in r.json()["errors"]], r.json()


def test_unknown_ids_are_404_and_a_token_is_needed(client, admin):
    assert client.get(f"{API}/runs/999/export?format=mat", headers=admin).status_code == 404
    assert client.get(f"{API}/runs/export?ids=999&format=zip", headers=admin).status_code == 404
    assert client.get(f"{API}/studies/999/export?format=h5", headers=admin).status_code == 404
    assert client.get(f"{API}/runs/999/report.pdf", headers=admin).status_code == 404
    assert client.get(f"{API}/runs/1/export?format=mat").status_code == 401
