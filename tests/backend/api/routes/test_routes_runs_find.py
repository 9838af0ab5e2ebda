"""Runs a team can find and reproduce: the experiment name on every run view, notes and tags
(who may edit them, validation, audit), search, re-run, provenance in the run detail."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

from bt_utils import queue, run_to_running

from rt_engine.core.channels import CHANNEL_NAMES

API = "/api/v1"


def _exp(client, headers, **spec) -> dict:
    body = {"record": "elcentro", "controller": "clipped-qft", "duration": 1.0, **spec}
    r = client.post(f"{API}/experiments", headers=headers, json=body)
    assert r.status_code == 201, r.text
    return r.json()


def _ids(client, headers, **params) -> list[int]:
    r = client.get(f"{API}/runs", headers=headers, params=params)
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["count"] == len(body["data"]) or "limit" in params
    return [x["id"] for x in body["data"]]


def test_experiment_name_on_list_detail_and_actions(client, operator):
    exp = _exp(client, operator, name="Damper sweep A")
    rid = exp["run_ids"][0]
    listed = client.get(f"{API}/runs", headers=operator).json()["data"]
    assert listed[0]["experiment_name"] == "Damper sweep A"
    assert client.get(f"{API}/runs/{rid}", headers=operator).json()["experiment_name"] == "Damper sweep A"
    r = client.post(f"{API}/runs/{rid}/cancel", headers=operator)
    assert r.json()["experiment_name"] == "Damper sweep A"
    unnamed = queue(client, operator)[0]
    assert client.get(f"{API}/runs/{unnamed}", headers=operator).json()["experiment_name"] == ""


def test_notes_and_tags_edited_by_operator_and_audited(client, operator, admin):
    exp = _exp(client, operator, name="notes")
    rid = exp["run_ids"][0]
    body = {"notes": "loose bolt on floor 2", "tags": ["Baseline", "damper-v2", "baseline"]}
    r = client.patch(f"{API}/runs/{rid}", headers=operator, json=body)
    assert r.status_code == 200, r.text
    assert r.json()["notes"] == "loose bolt on floor 2" and r.json()["tags"] == ["baseline", "damper-v2"]
    # a field left out is kept
    r = client.patch(f"{API}/runs/{rid}", headers=operator, json={"tags": ["x1"]})
    assert r.json()["notes"] == "loose bolt on floor 2" and r.json()["tags"] == ["x1"]
    r = client.patch(f"{API}/experiments/{exp['id']}", headers=operator,
                     json={"notes": "sweep", "tags": ["s1"]})
    assert r.status_code == 200 and r.json()["notes"] == "sweep" and r.json()["tags"] == ["s1"]
    assert client.get(f"{API}/experiments/{exp['id']}", headers=operator).json()["tags"] == ["s1"]
    audit = client.get(f"{API}/audit?action=run.annotate", headers=admin).json()["data"]
    assert len(audit) == 2 and audit[0]["target"] == f"run:{rid}"
    assert audit[0]["detail"]["tags"] == {"old": ["baseline", "damper-v2"], "new": ["x1"]}
    assert "notes" not in audit[0]["detail"]   # unchanged fields are not logged
    assert client.get(f"{API}/audit?action=experiment.annotate", headers=admin).json()["count"] == 1


def test_bad_tags_and_notes_are_422_naming_the_field(client, operator):
    rid = queue(client, operator)[0]
    for tags in (["has space"], ["a,b"], [""], ['q"uote'], ["x" * 33], [f"t{i}" for i in range(21)],
                 "notalist", [3]):
        r = client.patch(f"{API}/runs/{rid}", headers=operator, json={"tags": tags})
        assert r.status_code == 422, (tags, r.text)
        assert r.json()["errors"][0]["loc"][:2] == ["body", "tags"], (tags, r.json())
    r = client.patch(f"{API}/runs/{rid}", headers=operator, json={"notes": "n" * 10001})
    assert r.status_code == 422 and r.json()["errors"][0]["loc"] == ["body", "notes"]
    r = client.patch(f"{API}/runs/{rid}", headers=operator, json={"colour": "red"})
    assert r.status_code == 422
    assert client.patch(f"{API}/runs/999", headers=operator, json={"notes": "x"}).status_code == 404
    assert client.get(f"{API}/runs/{rid}", headers=operator).json()["tags"] == []


def test_who_may_edit_notes(client, admin, make_user):
    sub = make_user("operator", "submitter")
    rid = queue(client, sub)[0]
    eid = client.get(f"{API}/runs/{rid}", headers=sub).json()["experiment_id"]
    other_viewer = make_user("viewer")
    r = client.patch(f"{API}/runs/{rid}", headers=other_viewer, json={"notes": "mine now"})
    assert r.status_code == 403
    r = client.patch(f"{API}/experiments/{eid}", headers=other_viewer, json={"notes": "x"})
    assert r.status_code == 403
    # the submitter keeps the right after losing the operator role
    uid = next(u["id"] for u in client.get(f"{API}/users", headers=admin).json()["data"]
               if u["username"] == "submitter")
    assert client.patch(f"{API}/users/{uid}", headers=admin, json={"role": "viewer"}).status_code == 200
    assert client.post(f"{API}/runs/{rid}/rerun", headers=sub).status_code == 403   # no longer operator
    r = client.patch(f"{API}/runs/{rid}", headers=sub, json={"notes": "my own run"})
    assert r.status_code == 200 and r.json()["notes"] == "my own run"
    assert client.patch(f"{API}/experiments/{eid}", headers=sub, json={"tags": ["own"]}).status_code == 200
    assert client.patch(f"{API}/runs/{rid}", headers=admin, json={"notes": "admin too"}).status_code == 200


def test_search_by_text_tag_state_and_time(client, operator):
    a = _exp(client, operator, name="Northridge damper TEST", controller="passive-on")["run_ids"][0]
    b = _exp(client, operator, name="other")["run_ids"][0]
    c = _exp(client, operator, name="100%_done", record="northridge")
    c_run = c["run_ids"][0]
    client.patch(f"{API}/runs/{b}", headers=operator,
                 json={"notes": "Saw a Damper squeak", "tags": ["squeak"]})
    client.patch(f"{API}/experiments/{c['id']}", headers=operator, json={"tags": ["squeak", "night"]})

    assert _ids(client, operator, q="DAMPER") == [b, a]          # experiment name or run notes, any case
    assert _ids(client, operator, q="  damper  ") == [b, a]
    assert _ids(client, operator, q="%") == [c_run]              # LIKE wildcards are literal
    assert _ids(client, operator, q="%_d") == [c_run]
    assert _ids(client, operator, q="x_y") == []
    assert _ids(client, operator, tag="squeak") == [c_run, b]    # on the run, or on its experiment
    assert _ids(client, operator, tag="squeak,night") == [c_run]
    assert _ids(client, operator, tag="squea") == []             # whole tags only
    assert _ids(client, operator, q="damper", tag="squeak") == [b]
    assert _ids(client, operator, q="damper", controller="passive-on") == [a]
    assert _ids(client, operator, q="damper", record="elcentro", state="queued") == [b, a]
    assert _ids(client, operator, q="damper", state="completed") == []
    page = client.get(f"{API}/runs", headers=operator, params={"q": "damper", "limit": 1, "skip": 1}).json()
    assert page["count"] == 2 and [x["id"] for x in page["data"]] == [a]

    now = datetime.now(UTC)
    assert len(_ids(client, operator, since=(now - timedelta(minutes=5)).isoformat())) == 3
    assert _ids(client, operator, since=(now + timedelta(minutes=5)).isoformat()) == []
    assert _ids(client, operator, until=(now - timedelta(minutes=5)).isoformat()) == []
    # a naive time is UTC
    naive = (now + timedelta(minutes=5)).replace(tzinfo=None).isoformat()
    assert len(_ids(client, operator, until=naive)) == 3

    for params, field in (({"since": "yesterday"}, "since"), ({"until": "2026-13-40"}, "until"),
                          ({"tag": "bad tag"}, "tag"), ({"q": "x" * 201}, "q")):
        r = client.get(f"{API}/runs", headers=operator, params=params)
        assert r.status_code == 422 and r.json()["errors"][0]["loc"] == ["query", field], (params, r.text)


def test_rerun_queues_the_same_spec_as_a_new_experiment(client, operator, viewer, admin):
    exp = _exp(client, operator, name="first try", scale=0.3, duration=2.0,
               realism={"lvdt_noise_m": 1e-5}, limits={"stroke_m": 0.01})
    rid = exp["run_ids"][0]
    src = client.get(f"{API}/runs/{rid}", headers=operator).json()
    assert client.post(f"{API}/runs/{rid}/rerun", headers=viewer).status_code == 403
    r = client.post(f"{API}/runs/{rid}/rerun", headers=operator)
    assert r.status_code == 201, r.text
    out = r.json()
    assert out["source_run_id"] == rid and out["name"] == f"rerun of #{rid} (first try)"
    new = client.get(f"{API}/runs/{out['run_id']}", headers=operator).json()
    assert new["state"] == "queued" and new["experiment_id"] == out["experiment_id"] != src["experiment_id"]
    assert new["experiment_name"] == out["name"]
    for k in ("spec", "record", "controller", "rig", "mode", "hardware"):
        assert new[k] == src[k], k
    r = client.post(f"{API}/runs/{rid}/rerun", headers=operator, json={"name": "third", "priority": 5})
    assert r.status_code == 201 and r.json()["name"] == "third"
    assert client.get(f"{API}/runs/{r.json()['run_id']}", headers=operator).json()["priority"] == 5
    audit = client.get(f"{API}/audit?action=run.rerun", headers=admin).json()
    assert audit["count"] == 2 and audit["data"][1]["detail"]["run_id"] == out["run_id"]
    assert client.post(f"{API}/runs/999/rerun", headers=operator).status_code == 404
    bad = client.post(f"{API}/runs/{rid}/rerun", headers=operator, json={"priority": 5000})
    assert bad.status_code == 422 and bad.json()["errors"][0]["loc"] == ["body", "priority"]


def test_rerun_of_a_hardware_run_passes_the_envelope_check_again(client, operator, admin, engine_id):
    exp = _exp(client, operator, rig="shake-table", mode="realtime", duration=0.5)
    rid = exp["run_ids"][0]
    assert client.post(f"{API}/runs/{rid}/rerun", headers=operator).status_code == 201
    # the lab tightened the rig since: the same spec would now exceed the stroke limit
    r = client.put(f"{API}/rigs/shake-table/limits", headers=admin, json={"limits": {"stroke_m": 1e-7}})
    assert r.status_code == 200, r.text
    n_before = client.get(f"{API}/runs", headers=operator).json()["count"]
    r = client.post(f"{API}/runs/{rid}/rerun", headers=operator)
    assert r.status_code == 422 and r.json()["errors"][0]["loc"] == ["body", "limits"], r.text
    assert "stroke" in r.json()["detail"]
    assert client.get(f"{API}/runs", headers=operator).json()["count"] == n_before   # nothing stored


def test_provenance_in_the_run_detail(client, operator, engine_headers, engine_id):
    queue(client, operator)
    rid = run_to_running(client, engine_headers, engine_id)
    assert client.get(f"{API}/runs/{rid}", headers=operator).json()["provenance"] is None  # no software part
    rid2 = queue(client, operator)[0]
    r = client.post(f"{API}/engine/claim", headers=engine_headers, json={"engine_id": engine_id})
    assert r.json()["run_id"] == rid2
    snap = {"dt": 5e-4, "software": {"qftlab": "9.9", "numpy": "2.0", "git_commit": "ab" * 20},
            "provenance": {"spec_sha256": "s" * 64, "record_sha256": "r" * 64}}
    r = client.post(f"{API}/engine/runs/{rid2}/start", headers=engine_headers,
                    json={"snapshot": snap, "n_steps": 10, "channels": list(CHANNEL_NAMES)})
    assert r.status_code == 200, r.text
    prov = client.get(f"{API}/runs/{rid2}", headers=operator).json()["provenance"]
    assert prov == {"qftlab": "9.9", "numpy": "2.0", "git_commit": "ab" * 20, "spec_sha256": "s" * 64,
                    "record_sha256": "r" * 64}
