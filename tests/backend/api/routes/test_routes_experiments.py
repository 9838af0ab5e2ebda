"""Experiments: validation (422 naming the field), single runs and batches, nothing half-written."""

from __future__ import annotations

import pytest
from bt_utils import queue


def _post(client, h, **body):
    return client.post("/api/v1/experiments", headers=h, json=body)


def test_one_spec_queues_one_run_with_the_full_spec(client, operator):
    ids = queue(client, operator, scale=0.3, dt=2.5e-4)
    run = client.get(f"/api/v1/runs/{ids[0]}", headers=operator).json()
    assert run["state"] == "queued" and run["record"] == "elcentro" and run["controller"] == "clipped-qft"
    assert run["spec"]["scale"] == 0.3 and run["spec"]["dt"] == 2.5e-4
    assert run["spec"]["law"] == {"sc": 175.1, "feedback_sign": -1, "coupling": True}
    assert run["spec"]["realism"]["adc_bits"] is None and run["spec"]["rig"] == "virtual"
    from rt_engine.engine.executor import SPEC_KEYS

    assert set(run["spec"]) <= SPEC_KEYS    # the engine refuses unknown spec fields


def test_batch_is_records_times_controllers(client, operator):
    r = _post(client, operator, name="sweep", batch={"records": ["elcentro", "northridge"],
                                                     "controllers": ["passive-off", "passive-on",
                                                                     "clipped-qft"]})
    assert r.status_code == 201, r.text
    ids = r.json()["run_ids"]
    assert len(ids) == 6
    runs = client.get(f"/api/v1/runs?experiment_id={r.json()['id']}&limit=100", headers=operator).json()
    assert runs["count"] == 6
    assert {(x["record"], x["controller"]) for x in runs["data"]} == {
        (rec, c) for rec in ("elcentro", "northridge") for c in ("passive-off", "passive-on", "clipped-qft")}


@pytest.mark.parametrize("body, loc, words", [
    ({"scale": 0}, ["body", "scale"], "greater than 0"),
    ({"scale": -1}, ["body", "scale"], "greater than 0"),
    ({"dt": 0}, ["body", "dt"], "greater than 0"),
    ({"dt": 1e-3}, ["body", "dt"], "stability"),
    ({"dt": 0.1}, ["body", "dt"], "less than or equal"),
    ({"duration": 601}, ["body", "duration"], "less than or equal"),
    # issue 11: dt = 1e-12 was queued and the engine died allocating 7.28 TiB
    ({"dt": 1e-12}, ["body", "dt"], "steps"),
    ({"dt": 1e-12, "duration": 10}, ["body", "duration"], "dt"),
    ({"dt": 1e-5, "duration": 600}, ["body", "duration"], "MiB"),
    ({"controller": "pid"}, ["body", "controller"], "clipped-qft"),
    ({"record": "atlantis"}, ["body", "record"], "unknown record"),
    ({"rig": "moon-rig"}, ["body", "rig"], "unknown rig"),
    ({"mode": "slow"}, ["body", "mode"], "realtime"),
    ({"law": {"feedback_sign": 2}}, ["body", "law", "feedback_sign"], ""),
    ({"colour": "red"}, ["body", "colour"], "Extra inputs"),
    ({"design_id": 999}, ["body", "design_id"], "no design"),
    ({"record": {"upload_id": 999}}, ["body", "record", "upload_id"], "no uploaded record"),
    ({"batch": {"records": ["elcentro", "nope"]}}, ["body", "batch", "records", 1], "unknown record"),
], ids=lambda v: str(v)[:30])
def test_bad_spec_is_422_naming_the_field(client, operator, body, loc, words):
    before = client.get("/api/v1/runs", headers=operator).json()["count"]
    r = _post(client, operator, **body)
    assert r.status_code == 422, r.text
    errs = r.json()["errors"]
    assert any(e["loc"][:len(loc)] == loc for e in errs), errs
    assert words in r.json()["detail"]
    # nothing half-written (a batch failing on its 2nd record leaves no run)
    assert client.get("/api/v1/runs", headers=operator).json()["count"] == before


def test_hardware_rig_needs_realtime(client, operator, engine_id):
    r = _post(client, operator, rig="shake-table", mode="fast")
    assert r.status_code == 422 and r.json()["errors"][0]["loc"] == ["body", "mode"]
    r = _post(client, operator, rig="shake-table", mode="realtime")
    assert r.status_code == 201
    run = client.get(f"/api/v1/runs/{r.json()['run_ids'][0]}", headers=operator).json()
    assert run["hardware"] is True


def test_controller_tf_normalised(client, operator):
    ids = queue(client, operator, controller_tf={"gain": 2.0, "zeros": [-1.0], "poles": [[-2, 3], [-2, -3]]})
    spec = client.get(f"/api/v1/runs/{ids[0]}", headers=operator).json()["spec"]
    assert spec["controller_tf"] == {"gain": 2.0, "zeros": [[-1.0, 0.0]], "poles": [[-2.0, 3.0], [-2.0,
                                                                                                  -3.0]]}


def test_non_json_body_is_422(client, operator):
    r = client.post("/api/v1/experiments", headers={**operator, "Content-Type": "application/json"},
                    content=b"{not json")
    assert r.status_code == 422
    # not even text (found by schemathesis: FastAPI answered 400, undocumented): 422 naming the body
    r = client.post("/api/v1/experiments", headers={**operator, "Content-Type": "application/json"},
                    content=b'{"record": "\xff\xfe"}')
    assert r.status_code == 422 and r.json()["errors"][0]["loc"] == ["body"]


def test_get_experiment(client, operator):
    r = _post(client, operator, name="x")
    got = client.get(f"/api/v1/experiments/{r.json()['id']}", headers=operator).json()
    assert got == r.json()
    assert client.get("/api/v1/experiments/9999", headers=operator).status_code == 404


CORE_BAD = [   # specs the core refuses: the 422 says exactly what the core's error says, where
    {"scale": 0}, {"dt": 1e-3}, {"duration": 601}, {"controller": "pid"}, {"mode": "slow"},
    {"law": {"feedback_sign": 2}}, {"law": {"vmax": 3}}, {"realism": {"adc_bits": 1}},
    {"limits": {"stroke_m": -1}}, {"limits": {"warp": 1}},
    {"controller_tf": {"gain": 1, "poles": [[-1, "x"]]}},
    {"controller_tf": {"gain": 1}, "controller": "passive-on"},
    {"scale": -1, "dt": 0.05, "limits": {"force_n": "lots"}},
]


@pytest.mark.parametrize("body", CORE_BAD, ids=lambda b: str(b)[:40])
@pytest.mark.parametrize("path", ["/api/v1/experiments", "/api/v1/experiments/check"])
def test_the_422_locations_are_the_core_errors_own(client, operator, body, path):
    from rt_engine.core.runspec import RunSpec, SpecError

    with pytest.raises(SpecError) as core:
        RunSpec.from_dict(body)
    r = client.post(path, headers=operator, json={"record": "elcentro", **body})
    assert r.status_code == 422, r.text
    got = [(e["loc"], e["msg"]) for e in r.json()["errors"]]
    assert got == [(["body", *e.loc], e.msg) for e in core.value.errors]
    assert all(e["type"] == "value_error" for e in r.json()["errors"])


def test_a_batch_controller_is_checked_by_the_core_at_its_index(client, operator):
    r = _post(client, operator, batch={"controllers": ["passive-on", "lqr"]})
    assert r.status_code == 422, r.text
    assert [e["loc"] for e in r.json()["errors"]] == [["body", "batch", "controllers", 1]]
    assert "unknown 'lqr'" in r.json()["detail"]


def test_design_and_controller_tf_together_are_refused(client, operator):
    r = _post(client, operator, design_id=1, controller_tf={"gain": 1.0})
    assert r.status_code == 422 and r.json()["errors"][0]["loc"] == ["body", "design_id"], r.text
