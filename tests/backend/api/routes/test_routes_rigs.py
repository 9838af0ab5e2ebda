"""Rigs and lab-set limits: admins set them, every run on the rig gets them (tighter of)."""

from __future__ import annotations

from bt_utils import queue


def test_rigs_list_what_engines_advertise(client, viewer, engine_id):
    r = client.get("/api/v1/rigs", headers=viewer)
    assert r.status_code == 200
    names = {x["name"]: x for x in r.json()["data"]}
    assert "virtual" in names and engine_id in names["virtual"]["engine_ids"]
    assert names["virtual"]["lab_limits"] == {}


def test_a_rig_two_engines_advertise_lists_the_tighter_hard_limits(client, viewer, admin):
    for name, stroke, force in (("eng-a", 0.010, 2000), ("eng-b", 0.008, 2500)):
        token = client.post("/api/v1/engines/tokens", headers=admin, json={"name": name}).json()["token"]
        r = client.post("/api/v1/engine/register", headers={"Authorization": f"Bearer {token}"}, json={
            "name": name, "rigs": [{"name": "lab-rig", "kind": "network", "hardware": True,
                                    "limits": {"stroke_m": stroke, "force_n": force}}]})
        assert r.status_code == 200, r.text
    rig = {x["name"]: x for x in client.get("/api/v1/rigs", headers=viewer).json()["data"]}["lab-rig"]
    assert len(rig["engine_ids"]) == 2
    # either engine may claim a run on it, so the tighter of the two is what a run gets
    assert rig["hard_limits"]["stroke_m"] == 0.008 and rig["hard_limits"]["force_n"] == 2000
    assert rig["hard_limits"]["voltage_max"] == 5.0   # a key neither advertises: the Limits default


def test_admin_sets_limits_and_claims_get_the_tighter_of_both(client, admin, operator, engine_headers,
                                                              engine_id):
    r = client.put("/api/v1/rigs/virtual/limits", headers=admin,
                   json={"limits": {"stroke_m": 0.008, "force_n": 2500, "voltage_min": 0.5}})
    assert r.status_code == 200, r.text
    assert r.json()["lab_limits"] == {"force_n": 2500, "stroke_m": 0.008, "voltage_min": 0.5}
    # the experiment asks for a looser stroke, a tighter force and its own drift limit
    queue(client, operator, limits={"stroke_m": 0.012, "force_n": 2000, "drift_m": 0.05, "voltage_min": 0.2})
    spec = client.post("/api/v1/engine/claim", headers=engine_headers,
                       json={"engine_id": engine_id}).json()["spec"]
    assert spec["limits"] == {"stroke_m": 0.008, "force_n": 2000, "drift_m": 0.05, "voltage_min": 0.5}
    listed = {x["name"]: x for x in client.get("/api/v1/rigs", headers=operator).json()["data"]}
    assert listed["virtual"]["lab_limits"]["stroke_m"] == 0.008 and listed["virtual"]["updated_by"]
    audit = client.get("/api/v1/audit", headers=admin).json()["data"]
    assert any(a["action"] == "rig.limits.set" and a["target"] == "rig:virtual" for a in audit)


def test_deleting_limits_restores_the_experiments_own(client, admin, operator, engine_headers, engine_id):
    assert client.put("/api/v1/rigs/virtual/limits", headers=admin,
                      json={"limits": {"force_n": 1000}}).status_code == 200
    assert client.delete("/api/v1/rigs/virtual/limits", headers=admin).status_code == 204
    assert client.delete("/api/v1/rigs/virtual/limits", headers=admin).status_code == 404
    queue(client, operator, limits={"force_n": 2000})
    spec = client.post("/api/v1/engine/claim", headers=engine_headers,
                       json={"engine_id": engine_id}).json()["spec"]
    assert spec["limits"] == {"force_n": 2000}


def test_bad_limits_are_422_naming_the_field(client, admin):
    for body, field in (({"limits": {"stroke_m": -1}}, "stroke_m"),
                        ({"limits": {"warp_factor": 9}}, "warp_factor"),
                        ({"limits": {"force_n": "lots"}}, "force_n")):
        r = client.put("/api/v1/rigs/virtual/limits", headers=admin, json=body)
        assert r.status_code == 422, r.text
        assert field in r.json()["detail"], r.json()
    # nothing half-stored
    assert all(x["lab_limits"] == {} for x in client.get("/api/v1/rigs", headers=admin).json()["data"])


def test_only_admins_set_limits(client, operator, viewer):
    for h in (operator, viewer, {}):
        r = client.put("/api/v1/rigs/virtual/limits", headers=h, json={"limits": {"force_n": 1000}})
        assert r.status_code in (401, 403)


def test_one_merge_serves_the_claim_the_check_and_the_rigs_list(client, admin, operator, engine_headers,
                                                                 engine_id):
    import backend.crud.experiments
    import backend.crud.rigs
    from rt_engine.core.safety import tightest_limits

    # the backend has no merge of its own: it calls the core's
    assert backend.crud.rigs.tightest_limits is tightest_limits
    assert backend.crud.experiments.tightest_limits is tightest_limits
    assert not hasattr(backend.crud.rigs, "tighter_limits")
    lab = {"stroke_m": 0.008, "force_n": 2500, "voltage_min": 0.5}
    spec_limits = {"stroke_m": 0.012, "force_n": 2000, "drift_m": 0.05, "voltage_min": 0.2}
    assert client.put("/api/v1/rigs/virtual/limits", headers=admin, json={"limits": lab}).status_code == 200
    rig = {x["name"]: x for x in client.get("/api/v1/rigs", headers=operator).json()["data"]}["virtual"]
    # GET /rigs: the ceilings the form shows = the hard limits tightened by the lab's
    assert rig["effective_limits"] == tightest_limits(rig["hard_limits"], lab)
    assert rig["effective_limits"]["stroke_m"] == 0.008 and rig["effective_limits"]["voltage_min"] == 0.5
    # the check: hard, lab and the spec's own, all tightened together
    v = client.post("/api/v1/experiments/check", headers=operator,
                    json={"duration": 0.5, "limits": spec_limits}).json()
    assert v["limits"] == tightest_limits(rig["hard_limits"], lab, spec_limits)
    # the claim: the spec's tightened by the lab's (the engine applies the hard ones)
    queue(client, operator, limits=spec_limits)
    claimed = client.post("/api/v1/engine/claim", headers=engine_headers,
                          json={"engine_id": engine_id}).json()
    assert claimed["spec"]["limits"] == tightest_limits(spec_limits, lab)


def test_a_rig_with_no_lab_limits_has_its_hard_limits_as_ceilings(client, viewer, engine_id):
    for r in client.get("/api/v1/rigs", headers=viewer).json()["data"]:
        assert r["effective_limits"] == r["hard_limits"]
