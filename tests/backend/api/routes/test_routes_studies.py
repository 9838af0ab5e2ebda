"""Studies over REST (user side and study-runner side), on SQLite and Postgres: 422s naming the
field, the size cap, claim/resume, idempotent case storage, cancel, cases paging/filter/sort, CSV,
summary. The results posted here are real: computed by the core's CaseRunner."""

from __future__ import annotations

import csv
import io

import pytest

from rt_engine.core.study import CaseRunner

API = "/api/v1"
SPEC = {"name": "t", "base": {"record": "elcentro", "duration": 2.0},
        "grid": [{"param": "controller", "values": ["passive-on", "clipped-qft"]}],
        "random": {"samples": 3, "seed": 7,
                   "params": [{"param": "damper.alpha_a", "dist": "uniform", "pct": 20}]},
        "thresholds": {"J3": 1.0}}


def _post(client, h, body=SPEC):
    return client.post(f"{API}/studies", headers=h, json=body)


@pytest.fixture
def study(client, operator) -> dict:
    r = _post(client, operator)
    assert r.status_code == 201, r.text
    return r.json()


def _claim(client, eng, runner="r1"):
    return client.post(f"{API}/engine/studies/claim", headers=eng, json={"runner": runner})


def _results(spec: dict, indices) -> list[dict]:
    cr = CaseRunner(spec)
    return [cr.run(i) for i in indices]


def _send(client, eng, sid, results, runner="r1"):
    r = client.post(f"{API}/engine/studies/{sid}/cases", headers=eng,
                    json={"runner": runner, "results": results, "cases_per_s": 10.0})
    assert r.status_code == 200, r.text
    return r.json()


def test_post_study_queues_it_with_its_case_count(client, study):
    assert study["state"] == "queued" and study["n_cases"] == 6 and study["n_done"] == 0
    assert study["spec"]["base"]["record"] == "elcentro" and study["spec"]["envelope_limits"]["stroke_m"] > 0


@pytest.mark.parametrize("body, loc", [
    ({**SPEC, "base": {"scale": -1}}, ["body", "base", "scale"]),
    ({**SPEC, "grid": [{"param": "no.such", "values": [1]}]}, ["body", "grid", 0, "param"]),
    ({**SPEC, "grid": [{"param": "dt", "values": [5e-4, 2e-3]}]}, ["body", "grid", 0, "values", 1]),
    ({**SPEC, "grid": [{"param": "record", "values": ["elcentro", "nowhere"]}]},
     ["body", "grid", 0, "values", 1]),
    ({**SPEC, "random": {"samples": 2, "params": [{"param": "law.sc", "dist": "uniform", "pct": 5}]}},
     ["body", "random", "params", 0, "param"]),
    ({**SPEC, "base": {"rig": "shake-table"}}, ["body", "base", "rig"]),
    ({**SPEC, "thresholds": {"J9": 1}}, ["body", "thresholds", "J9"]),
], ids=["scale", "grid-param", "dt-unstable", "record", "random-param", "rig", "threshold"])
def test_bad_study_is_422_naming_the_field(client, operator, body, loc):
    r = _post(client, operator, body)
    assert r.status_code == 422, r.text
    assert r.json()["errors"][0]["loc"] == loc, r.json()


def test_size_cap_has_a_clear_message(client, operator):
    body = {**SPEC, "random": {"samples": 20_000, "params": SPEC["random"]["params"]}}
    r = _post(client, operator, body)
    assert r.status_code == 422
    assert "40000 cases" in r.json()["detail"] and "20000" in r.json()["detail"]


def test_viewer_cannot_post(client, viewer):
    assert _post(client, viewer).status_code == 403


def test_claim_store_idempotent_finish(client, operator, engine_headers, study):
    r = _claim(client, engine_headers)
    assert r.status_code == 200, r.text
    ans = r.json()
    sid = ans["study_id"]
    assert sid == study["id"] and ans["done"] == [] and "elcentro" in ans["records"]
    res = _results(ans["spec"], range(4))
    assert _send(client, engine_headers, sid, res[:3])["stored"] == 3
    again = _send(client, engine_headers, sid, res)          # 0..2 again plus 3: only 3 is new
    assert again["stored"] == 1 and again["n_done"] == 4 and not again["stop"]
    s = client.get(f"{API}/studies/{sid}", headers=operator).json()
    assert s["state"] == "running" and s["n_done"] == 4 and s["progress"] == pytest.approx(4 / 6)
    assert s["cases_per_s"] == 10.0 and s["eta_s"] == pytest.approx(0.2)
    # a restarted runner of the same name gets the study back, with what is stored
    r = _claim(client, engine_headers)
    assert r.status_code == 200 and r.json()["done"] == [0, 1, 2, 3]
    _send(client, engine_headers, sid, _results(ans["spec"], [4, 5]))
    r = client.post(f"{API}/engine/studies/{sid}/finish", headers=engine_headers,
                    json={"runner": "r1", "state": "completed"})
    assert r.status_code == 200 and r.json()["state"] == "completed"
    s = client.get(f"{API}/studies/{sid}", headers=operator).json()
    assert s["n_done"] == 6 and s["claims"] == 2
    cases = client.get(f"{API}/studies/{sid}/cases", headers=operator).json()
    assert cases["count"] == 6 and [c["index"] for c in cases["data"]] == list(range(6))
    assert cases["data"][0]["indices"]["J1"] == res[0]["indices"]["J1"]       # stored as computed


def test_another_runner_does_not_take_a_live_study(client, engine_headers, study):
    assert _claim(client, engine_headers, "r1").status_code == 200
    assert _claim(client, engine_headers, "r2").status_code == 204


def test_stale_study_is_taken_over_and_the_old_runner_told_to_stop(client, app, engine_headers, study):
    app.state.settings.STUDY_RUNNER_TIMEOUT = 0.01
    sid = _claim(client, engine_headers, "r1").json()["study_id"]
    import time

    time.sleep(0.05)
    r = _claim(client, engine_headers, "r2")
    assert r.status_code == 200 and r.json()["study_id"] == sid
    spec = r.json()["spec"]
    old = _send(client, engine_headers, sid, _results(spec, [0]), runner="r1")
    assert old["stop"] and old["stored"] == 0 and "r2" in old["reason"]


def test_cancel_stops_the_runner(client, operator, engine_headers, study):
    sid = _claim(client, engine_headers).json()["study_id"]
    r = client.post(f"{API}/studies/{sid}/cancel", headers=operator)
    assert r.status_code == 200 and r.json()["state"] == "cancelled"
    hb = client.post(f"{API}/engine/studies/{sid}/heartbeat", headers=engine_headers, json={"runner": "r1"})
    assert hb.json()["stop"] is True
    assert client.post(f"{API}/studies/{sid}/cancel", headers=operator).status_code == 409


def test_cases_filter_sort_csv_summary(client, operator, engine_headers, study):
    ans = _claim(client, engine_headers).json()
    sid = ans["study_id"]
    res = _results(ans["spec"], range(6))
    _send(client, engine_headers, sid, res)
    j1 = sorted((r["indices"]["J1"], r["index"]) for r in res)
    page = client.get(f"{API}/studies/{sid}/cases", headers=operator,
                      params={"sort": "J1", "order": "desc", "limit": 2}).json()
    assert page["count"] == 6 and [c["index"] for c in page["data"]] == [j1[-1][1], j1[-2][1]]
    mid = j1[2][0]
    f = client.get(f"{API}/studies/{sid}/cases", headers=operator, params={"where": [f"J1>{mid!r}"]}).json()
    assert {c["index"] for c in f["data"]} == {i for v, i in j1 if v > mid}
    g = client.get(f"{API}/studies/{sid}/cases", headers=operator, params={"group": 1}).json()
    assert [c["index"] for c in g["data"]] == [3, 4, 5]
    bad = client.get(f"{API}/studies/{sid}/cases", headers=operator, params={"where": ["J1>>1"]})
    assert bad.status_code == 422 and bad.json()["errors"][0]["loc"] == ["query", "where", 0]
    one = client.get(f"{API}/studies/{sid}/cases/4", headers=operator).json()
    assert one["params"]["damper"]["alpha_a"] == res[4]["varied"]["damper.alpha_a"]
    text = client.get(f"{API}/studies/{sid}/cases.csv", headers=operator).text
    rows = list(csv.DictReader(io.StringIO(text)))
    assert len(rows) == 6 and rows[2]["controller"] == "passive-on"
    assert float(rows[5]["J1"]) == res[5]["indices"]["J1"]
    assert float(rows[5]["damper.alpha_a"]) == res[5]["varied"]["damper.alpha_a"]
    summ = client.get(f"{API}/studies/{sid}/summary", headers=operator,
                      params={"threshold": ["J2<0.5"]}).json()
    assert [g["values"] for g in summ["groups"]] == [{"controller": "passive-on"},
                                                     {"controller": "clipped-qft"}]
    g0 = summ["groups"][0]
    vals = [r["indices"]["J1"] for r in res[:3]]
    assert g0["n"] == 3 and g0["stats"]["J1"]["max"] == max(vals) and g0["stats"]["J1"]["min"] == min(vals)
    assert set(g0["fractions"]) >= {"J1<1", "J2<1", "tripped", "failed", "J3<1", "J2<0.5"}
    assert g0["counts"]["J1<1"] == sum(v < 1 for v in vals)
