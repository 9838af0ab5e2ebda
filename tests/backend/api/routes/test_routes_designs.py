"""Designs: evaluate without storing, save, read back, run one; bad descriptions are 422."""

from __future__ import annotations

import pytest
from bt_utils import queue, sqlite_db

from rt_engine.control import paper


@pytest.fixture(scope="module")
def preset_result():
    from rt_engine.qft import evaluate_design

    return evaluate_design({"preset": "paper-clipped"})


@pytest.fixture
def db(tmp_path):
    """SQLite only here: this module tests the API, not the data layer (which runs on both)."""
    yield from sqlite_db(tmp_path)


def test_evaluate_does_not_store(client, operator, preset_result):
    r = client.post("/api/v1/designs/evaluate", headers=operator,
                    json={"description": {"preset": "paper-clipped"}})
    assert r.status_code == 200, r.text
    assert r.json()["frequencies_hz"] == preset_result["frequencies_hz"]
    assert r.json()["controller"]["gain"] == pytest.approx(paper.EQ39_GAIN)
    assert client.get("/api/v1/designs", headers=operator).json()["count"] == 0


def test_save_read_and_run_a_design(client, operator, viewer):
    r = client.post("/api/v1/designs", headers=operator,
                    json={"name": "eq39", "description": {"preset": "paper-clipped"}})
    assert r.status_code == 201, r.text
    d = r.json()
    assert d["controller_tf"]["gain"] == pytest.approx(paper.EQ39_GAIN)
    assert sorted(z[0] for z in d["controller_tf"]["zeros"]) == pytest.approx(sorted(paper.EQ39_ZEROS))
    got = client.get(f"/api/v1/designs/{d['id']}", headers=viewer).json()
    assert got["result"]["bounds"] == d["result"]["bounds"]
    rid = queue(client, operator, design_id=d["id"])[0]
    spec = client.get(f"/api/v1/runs/{rid}", headers=operator).json()["spec"]
    assert spec["design_id"] == d["id"] and spec["controller_tf"] == d["controller_tf"]


def test_bad_description_is_422(client, operator):
    r = client.post("/api/v1/designs/evaluate", headers=operator, json={"description": {"warp": 9}})
    assert r.status_code == 422 and r.json()["errors"][0]["loc"] == ["body", "description"]
    assert "warp" in r.json()["detail"]
    r = client.post("/api/v1/designs", headers=operator, json={"description": {}})
    assert r.status_code == 422 and r.json()["errors"][0]["loc"] == ["body", "name"]


def test_unknown_design_404(client, viewer):
    assert client.get("/api/v1/designs/424242", headers=viewer).status_code == 404
