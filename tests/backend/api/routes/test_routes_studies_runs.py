"""Studies over REST, the parts beyond the results (SQLite and Postgres): the template of a saved
design as a random axis (422 naming the field for an unknown design), the full signals of chosen
cases stored as runs (equal to the stored indices, plotted by the run routes, idempotent), a case
queued as an ordinary paced run, and live progress over WebSocket."""

from __future__ import annotations

import pytest

from rt_engine.core.study import CaseRunner

API = "/api/v1"
BASE = {"record": "elcentro", "duration": 1.5}


@pytest.fixture
def design(client, operator) -> dict:
    r = client.post(f"{API}/designs", headers=operator,
                    json={"name": "eq39", "description": {"preset": "paper-clipped"}})
    assert r.status_code == 201, r.text
    return r.json()


def _study(client, h, body) -> dict:
    r = client.post(f"{API}/studies", headers=h, json=body)
    assert r.status_code == 201, r.text
    return r.json()


def _run_all(client, eng, sid: int, runner: str = "r1") -> list[dict]:
    """Claim the study and store every case (computed by the core, as the runner does), finish it."""
    ans = client.post(f"{API}/engine/studies/claim", headers=eng, json={"runner": runner}).json()
    assert ans["study_id"] == sid
    cr = CaseRunner(ans["spec"])
    res = [cr.run(i) for i in range(len(ans["done"]), _n(client, eng, ans))]
    r = client.post(f"{API}/engine/studies/{sid}/cases", headers=eng, json={"runner": runner, "results": res})
    assert r.status_code == 200, r.text
    r = client.post(f"{API}/engine/studies/{sid}/finish", headers=eng,
                    json={"runner": runner, "state": "completed"})
    assert r.status_code == 200 and r.json()["state"] == "completed", r.text
    return res


def _n(client, eng, ans) -> int:
    from rt_engine.core.study import parse_study

    return parse_study(ans["spec"]).n_cases


def test_template_of_a_saved_design_is_sampled(client, operator, engine_headers, design):
    t = client.get(f"{API}/studies/templates/{design['id']}", headers=operator).json()
    assert t["n_vertices"] == 4 and t["controller"] == "clipped-qft"
    assert [p["to"] for p in t["params"]] == ["structure.c1", "structure.k1"]
    body = {"base": {**BASE, "design_id": design["id"]},
            "random": {"samples": 2, "seed": 4, "nominal": True, "template": {"design_id": design["id"]}}}
    s = _study(client, operator, body)
    assert s["n_cases"] == 1 + 4 + 2
    tpl = s["spec"]["random"]["template"]
    assert tpl["design_id"] == design["id"] and tpl["design"] == "eq39" and tpl["params"] == t["params"]
    assert s["spec"]["base"]["controller_tf"] == design["controller_tf"]
    res = _run_all(client, engine_headers, s["id"])
    assert all(r["status"] == "ok" for r in res)
    one = client.get(f"{API}/studies/{s['id']}/cases/2", headers=operator).json()
    assert one["params"]["structure"]["c1"] == pytest.approx(0.95)
    assert one["params"]["structure"]["k1"] == pytest.approx(1.05)
    assert one["varied"]["template.k11"] == pytest.approx(56720 * 1.05)


@pytest.mark.parametrize("template, loc", [
    ({"design_id": 9999}, ["body", "random", "template", "design_id"]),
    ({"design_id": "x"}, ["body", "random", "template", "design_id"]),
    ({"design_id": "DESIGN", "map": {"zz": "damper.eta"}}, ["body", "random", "template", "map", "zz"]),
    ({"design_id": "DESIGN", "map": {"c11": "law.sc"}}, ["body", "random", "template", "map", "c11"]),
], ids=["unknown-design", "not-an-id", "unknown-map-key", "bad-target"])
def test_bad_template_is_422_naming_the_field(client, operator, design, template, loc):
    template = {k: (design["id"] if v == "DESIGN" else v) for k, v in template.items()}
    r = client.post(f"{API}/studies", headers=operator,
                    json={"base": BASE, "random": {"samples": 1, "template": template}})
    assert r.status_code == 422, r.text
    assert r.json()["errors"][0]["loc"] == loc, r.json()


def test_template_preview_of_an_unknown_design_is_404(client, viewer):
    assert client.get(f"{API}/studies/templates/9999", headers=viewer).status_code == 404


def test_model_design_template_says_what_the_model_spans(client, operator):
    r = client.post(f"{API}/designs", headers=operator,
                    json={"name": "eq50", "description": {"preset": "paper-model"}})
    d = r.json()
    r = client.post(f"{API}/studies", headers=operator,
                    json={"base": BASE, "random": {"samples": 1, "template": {"design_id": d["id"]}}})
    assert r.status_code == 422 and "a1, a2, z0 are left to the time-domain model" in r.text
    r = client.post(f"{API}/studies", headers=operator, json={"base": BASE, "random": {
        "samples": 1, "template": {"design_id": d["id"], "map": {"a2": "damper.k0a"}}}})
    assert r.status_code == 201 and r.json()["n_cases"] == 3
    assert client.get(f"{API}/studies/templates/{d['id']}", headers=operator).status_code == 422


SIG = {"name": "sig", "base": BASE,
       "grid": [{"param": "controller", "values": ["passive-on", "clipped-qft"]}],
       "random": {"samples": 3, "seed": 2,
                  "params": [{"param": "structure.k1", "dist": "uniform", "pct": 10}]}}


def test_signals_of_the_worst_cases_are_stored_as_runs(client, operator, viewer, engine_headers):
    s = _study(client, operator, SIG)
    early = client.post(f"{API}/studies/{s['id']}/signals", headers=operator, json={"worst": 2})
    assert early.status_code == 409                                   # not finished yet
    res = _run_all(client, engine_headers, s["id"])
    assert client.post(f"{API}/studies/{s['id']}/signals", headers=viewer, json={}).status_code == 403
    r = client.post(f"{API}/studies/{s['id']}/signals", headers=operator, json={"worst": 2, "by": "J1"})
    assert r.status_code == 200, r.text
    runs = r.json()["runs"]
    worst = sorted(res, key=lambda x: -x["indices"]["J1"])[:2]
    assert [x["index"] for x in runs] == [w["index"] for w in worst]
    assert all(x["created"] and x["max_rel_diff"] < 1e-9 for x in runs)
    for x, w in zip(runs, worst, strict=True):
        run = client.get(f"{API}/runs/{x['run_id']}", headers=viewer).json()
        assert run["state"] == "completed" and run["mode"] == "fast" and run["rig"] == "virtual"
        assert run["n_steps"] == 3000 and run["stored_until"] == 3001
        assert f"case {w['index']}" in run["notes"] and "structure.k1" in run["notes"]
        ind = client.get(f"{API}/runs/{x['run_id']}/indices", headers=viewer).json()["indices"]
        for k in ("J1", "J3", "stroke_m"):
            assert ind.get(k, w["indices"][k]) == w["indices"][k]     # the maxima: bit for bit
        assert ind["J1"] == w["indices"]["J1"]
        sig = client.get(f"{API}/runs/{x['run_id']}/signals", headers=viewer,
                         params={"channels": "t,x1", "max_points": 100}).json()
        d = sig["decimation"]
        assert len(sig["data"]) <= 100 and sig["data"][-1][0] == pytest.approx(3000 // d * d * 5e-4)
        assert max(abs(row[1]) for row in sig["data"]) * 100 <= w["indices"]["J3"]
        case = client.get(f"{API}/studies/{s['id']}/cases/{w['index']}", headers=viewer).json()
        assert case["runs"] == [{"run_id": x["run_id"], "kind": "signals"}]
    again = client.post(f"{API}/studies/{s['id']}/signals", headers=operator,
                        json={"cases": [worst[0]["index"]]}).json()["runs"]
    assert again == [{"index": worst[0]["index"], "run_id": runs[0]["run_id"], "created": False,
                      "max_rel_diff": None}]                          # idempotent: the same run


@pytest.mark.parametrize("body, loc", [
    ({"cases": [99]}, ["body", "cases", 0]),
    ({"cases": [1, 1]}, ["body", "cases"]),
    ({"worst": 11}, ["body", "worst"]),
    ({"by": "J9"}, ["body", "by"]),
], ids=["no-such-case", "repeated", "too-many", "unknown-index"])
def test_bad_signals_request_is_422(client, operator, engine_headers, body, loc):
    s = _study(client, operator, SIG)
    _run_all(client, engine_headers, s["id"])
    r = client.post(f"{API}/studies/{s['id']}/signals", headers=operator, json=body)
    assert r.status_code == 422, r.text
    assert r.json()["errors"][0]["loc"][:len(loc)] == loc, r.json()


def test_signals_whose_indices_differ_are_refused_and_nothing_is_stored(client, app, operator,
                                                                         engine_headers):
    s = _study(client, operator, SIG)
    _run_all(client, engine_headers, s["id"])
    from backend.models import StudyCase

    with app.state.sessionmaker() as session:      # a stored result that the simulation does not give
        c = session.get(StudyCase, (s["id"], 1))
        c.j2 = c.j2 * (1 + 1e-6)
        session.commit()
    n_runs = client.get(f"{API}/runs", headers=operator).json()["count"]
    r = client.post(f"{API}/studies/{s['id']}/signals", headers=operator, json={"cases": [0, 1]})
    assert r.status_code == 409 and "case 1" in r.text and "nothing was stored" in r.text
    assert client.get(f"{API}/runs", headers=operator).json()["count"] == n_runs


def test_run_this_case_queues_a_paced_run(client, operator, engine_headers):
    body = {"base": BASE, "grid": [{"param": "controller", "values": ["passive-on", "clipped-qft"]},
                                   {"param": "scale", "values": [0.3]}]}
    s = _study(client, operator, body)
    _run_all(client, engine_headers, s["id"])
    r = client.post(f"{API}/studies/{s['id']}/cases/1/run", headers=operator)
    assert r.status_code == 201, r.text
    ans = r.json()
    assert ans["dropped"] == [] and len(ans["run_ids"]) == 1
    run = client.get(f"{API}/runs/{ans['run_ids'][0]}", headers=operator).json()
    assert run["state"] == "queued" and run["mode"] == "realtime" and run["rig"] == "virtual"
    assert run["controller"] == "clipped-qft"
    assert run["spec"]["scale"] == 0.3 and run["spec"]["duration"] == 1.5
    assert client.get(f"{API}/studies/{s['id']}/cases/1", headers=operator).json()["runs"] == [
        {"run_id": ans["run_ids"][0], "kind": "queued"}]
    assert client.post(f"{API}/studies/{s['id']}/cases/7/run", headers=operator).status_code == 422


def test_run_a_perturbed_case_needs_the_nominal_plant_accepted(client, operator, engine_headers):
    s = _study(client, operator, SIG)
    _run_all(client, engine_headers, s["id"])
    r = client.post(f"{API}/studies/{s['id']}/cases/4/run", headers=operator, json={})
    assert r.status_code == 422 and r.json()["errors"][0]["loc"] == ["body", "nominal_plant"]
    assert "structure.k1" in r.text
    r = client.post(f"{API}/studies/{s['id']}/cases/4/run", headers=operator, json={"nominal_plant": True})
    assert r.status_code == 201 and r.json()["dropped"] == ["structure.k1"]
    r = client.post(f"{API}/studies/{s['id']}/cases/4/run", headers=operator,
                    json={"nominal_plant": True, "rig": "no-such-rig"})
    assert r.status_code == 422


def test_live_progress_over_websocket(client, operator, viewer, engine_headers):
    s = _study(client, operator, SIG)
    tok = viewer["Authorization"].split()[1]
    ans = client.post(f"{API}/engine/studies/claim", headers=engine_headers, json={"runner": "r1"}).json()
    cr = CaseRunner(ans["spec"])
    with client.websocket_connect(f"{API}/studies/{s['id']}/live?token={tok}") as ws:
        first = ws.receive_json()
        assert first["type"] == "status" and first["study_id"] == s["id"] and first["state"] == "running"
        assert first["n_done"] == 0 and "spec" not in first
        client.post(f"{API}/engine/studies/{s['id']}/cases", headers=engine_headers,
                    json={"runner": "r1", "results": [cr.run(i) for i in range(3)], "cases_per_s": 5.0})
        m = ws.receive_json()
        assert m["type"] == "status" and m["n_done"] == 3 and m["cases_per_s"] == 5.0
        client.post(f"{API}/engine/studies/{s['id']}/cases", headers=engine_headers,
                    json={"runner": "r1", "results": [cr.run(i) for i in range(3, 6)]})
        assert ws.receive_json()["n_done"] == 6
        client.post(f"{API}/engine/studies/{s['id']}/finish", headers=engine_headers,
                    json={"runner": "r1", "state": "completed"})
        m = ws.receive_json()
        assert m["type"] == "status" and m["state"] == "completed"
        assert ws.receive_json() == {"type": "end", "state": "completed"}
    # a finished study: its status, then end
    with client.websocket_connect(f"{API}/studies/{s['id']}/live?token={tok}") as ws:
        assert ws.receive_json()["state"] == "completed"
        assert ws.receive_json()["type"] == "end"


@pytest.mark.parametrize("token, code", [("nope", 4401), (None, 4404)], ids=["bad-token", "unknown-study"])
def test_live_progress_refusals(client, viewer, token, code):
    tok = token or viewer["Authorization"].split()[1]
    with client.websocket_connect(f"{API}/studies/9999/live?token={tok}") as ws:
        m = ws.receive_json()
        assert m == {"type": "error", "code": code, "detail": m["detail"]}


def test_python_client_methods(app, client, operator, engine_headers, design):
    from fastapi.testclient import TestClient

    from qftlab.client import ApiError, Client

    py = object.__new__(Client)
    py.http = TestClient(app, base_url="http://testserver/api/v1", headers=operator)
    assert py.design_template(design["id"])["n_vertices"] == 4
    s = py.submit_study(SIG)
    _run_all(client, engine_headers, s["id"])
    runs = py.study_signals(s["id"], worst=1)
    assert len(runs) == 1 and runs[0]["created"]
    assert py.study_signals(s["id"], cases=[runs[0]["index"]])[0]["run_id"] == runs[0]["run_id"]
    with pytest.raises(ApiError) as e:
        py.run_study_case(s["id"], 4)
    assert e.value.status == 422 and "nominal_plant" in str(e.value)
    ans = py.run_study_case(s["id"], 4, nominal_plant=True, mode="fast")
    assert ans["dropped"] == ["structure.k1"] and len(ans["run_ids"]) == 1
